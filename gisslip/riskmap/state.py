"""What a render keeps from block to block in one process: open readers, work arrays, block buffers, trees.

A render creates one :class:`BlockState` and hands it to every block it computes; on a dask
cluster it is scattered to the workers, and a pickled state arrives empty (each process
opens its own readers). Nothing here is module-level: two renders in one process, or a
render and a ``predict_at``, never share a cache.
"""

from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

#: Written block buffers kept for the next blocks of a process (bounded memory).
MAX_FREE_BLOCKS = 2


class BlockState:
    """Per-process caches of one render.

    - :meth:`reader`: an open dataset per file and thread (an open costs ~6 ms, a few per
      block), never shared with a forked child;
    - :meth:`scratch`: a work array per name and thread, reused from block to block;
    - :meth:`block_buffer` / :meth:`recycle_block`: written block buffers, reused;
    - :meth:`cached`: one derived value (e.g. footprint trees) per key, the last key only.
    """

    def __init__(self, max_free_blocks: int = MAX_FREE_BLOCKS) -> None:
        self.max_free_blocks = max_free_blocks
        self._local = threading.local()
        self._lock = threading.Lock()
        self._free: list[np.ndarray] = []
        self._opened: list[tuple[int, Any]] = []  # (pid, dataset) of every thread, for close()
        self._derived: dict[str, Any] = {}

    # pickled (to a dask worker) a state travels empty: handles and buffers stay in their process
    def __getstate__(self) -> dict:
        return {"max_free_blocks": self.max_free_blocks}

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state)  # type: ignore[misc]  # re-initialise the caches of this process

    def scratch(self, name: str, shape: tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
        """A work array of this thread, reused from block to block (contents undefined).

        Fresh multi-megabyte arrays for every block cost page faults, which two threads of one
        process take in turn: the block inputs ran no faster on 2 threads than on 1. One array
        per name and thread, as large as the largest asked for, keeps memory bounded.
        """
        arrays = getattr(self._local, "arrays", None)
        if arrays is None:
            arrays = self._local.arrays = {}
        dtype = np.dtype(dtype)
        n = int(np.prod(shape))
        flat = arrays.get(name)
        # a view of one flat array that only ever grows: blocks of two widths (a row's last
        # block is narrower) reuse it instead of replacing it twice a row
        if flat is None or flat.dtype != dtype or flat.size < n:
            flat = arrays[name] = np.empty(n, dtype)
        return flat[:n].reshape(shape)

    def block_buffer(self, shape: tuple[int, ...]) -> np.ndarray:
        """An output buffer for one block: a written one recycled (see :meth:`recycle_block`) or new.

        A block's bands are ~20 MB per million cells; allocating them afresh for every block
        costs page faults that threads of one process (the single-process writer and kernel,
        dask's worker threads) take in turn.
        """
        with self._lock:
            for i, a in enumerate(self._free):
                if a.shape == shape:
                    return self._free.pop(i)
        return np.empty(shape, np.float32)

    def recycle_block(self, block: np.ndarray) -> None:
        """Offer a block buffer, once written and referenced by nothing else, to the next
        :meth:`block_buffer` (only arrays that own writable memory qualify)."""
        if block.base is not None or not block.flags.writeable or not block.flags.c_contiguous:
            return
        with self._lock:
            self._free.append(block)
            del self._free[:-self.max_free_blocks]  # the oldest go: an odd edge-block shape does not stay

    def reader(self, path: str) -> Any:
        """An open dataset for reading ``path``, kept per thread across blocks. Keyed by the
        file's size and modification time, so a file rewritten between renders is opened afresh."""
        import rasterio

        st = os.stat(path)
        key = (path, st.st_size, st.st_mtime_ns)
        cache = getattr(self._local, "datasets", None)
        if cache is None or getattr(self._local, "pid", None) != os.getpid():
            # a forked child must not read through its parent's handles: they share the file
            # offset, and two processes seeking one descriptor read each other's tiles
            cache = self._local.datasets = {}
            self._local.pid = os.getpid()
        ds = cache.get(key)
        if ds is None or ds.closed:
            for old in [k for k in cache if k[0] == path]:
                cache.pop(old).close()
            ds = cache[key] = rasterio.open(path)
            with self._lock:
                self._opened.append((os.getpid(), ds))
        return ds

    def cached(self, key: str, make: Any) -> Any:
        """``make()``, computed once per key and process; only the last key is kept (bounded)."""
        with self._lock:
            if key in self._derived:
                return self._derived[key]
        value = make()
        with self._lock:
            self._derived = {key: value}
        return value

    def close(self) -> None:
        """Close the datasets this process opened (any thread's) and drop the buffers and work arrays.

        A forked child's inherited handles are its parent's to close. The state stays usable:
        the next :meth:`reader` opens afresh.
        """
        pid = os.getpid()
        with self._lock:
            opened, self._opened = self._opened, []
            self._free.clear()
            self._derived = {}
        for owner, ds in opened:
            if owner == pid:
                ds.close()
        self._local.arrays = {}
