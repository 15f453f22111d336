"""The camera views (a part of the viewer): the 3D view and the map view (straight down, north
up), fitted to the terrain's extent and the current session's vertical exaggeration.

Given the viewer's state only (the terrain grid, the server's initial camera and its clients).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from .terrain import TerrainGrid

__all__ = ["Camera"]


class CameraState(Protocol):
    """What the camera reads of the viewer's state."""

    exaggeration: float
    server: Any

    @property
    def grid(self) -> TerrainGrid: ...


class Camera:
    """Where the cameras look: the initial camera, and a client's camera on the 3D or map view."""

    #: Vertical field of view of the map view, degrees: narrow, so the perspective camera
    #: looking straight down is close to an orthographic map (little relief displacement).
    MAP_FOV_DEG = 12.0
    FOV_3D_DEG = 60.0

    def __init__(self, state: CameraState) -> None:
        self.state = state

    def _size(self) -> float:
        xmin, ymin, xmax, ymax = self.state.grid.extent
        return max(xmax - xmin, ymax - ymin, 1.0)

    def setup(self) -> None:
        """The server's initial camera: the 3D view, its clipping planes fitted to the terrain."""
        cam = self.state.server.initial_camera
        size = self._size()
        cam.fov = math.radians(self.FOV_3D_DEG)
        cam.near, cam.far = size / 1000, size * 20
        pos, look = self.view_3d()
        cam.look_at = look
        cam.position = pos
        cam.up = (0.0, 0.0, 1.0)

    def _panel_offset(self) -> float:
        """East shift of the look-at point so the terrain is not under the control panel."""
        xmin, _, xmax, _ = self.state.grid.extent
        return 0.12 * (xmax - xmin)

    def view_3d(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(camera position, look-at) of the 3D view: from the south, above, at the current exaggeration."""
        size = self._size()
        zc = float(np.mean(self.state.grid.z_range)) * self.state.exaggeration
        dx = self._panel_offset()
        return (dx, -0.95 * size, zc + 0.75 * size), (dx, 0.0, zc)

    def view_map(self) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
        """(camera position, look-at, distance) of the map view: straight down, north up."""
        st = self.state
        xmin, ymin, xmax, ymax = st.grid.extent
        half = 0.5 * max(ymax - ymin, (xmax - xmin) * 0.8, 1.0) * 1.05
        zmax = st.grid.z_range[1] * st.exaggeration
        dist = half / math.tan(math.radians(self.MAP_FOV_DEG) / 2)
        dx = self._panel_offset()
        # a hair south of straight down, so the orbit controls keep north at the top
        return (dx, -1e-5 * dist, zmax + dist), (dx, 0.0, 0.0), dist

    def set_view(self, view: str, client: Any = None) -> None:
        """Point a client's camera (all clients when None) at the 3D view or the map view."""
        clients = [client] if client is not None else list(self.state.server.get_clients().values())
        size = self._size()
        for c in clients:
            cam = c.camera
            with c.atomic():
                if view == "map":
                    pos, look, dist = self.view_map()
                    cam.fov = math.radians(self.MAP_FOV_DEG)
                    # near plane as in 3D: zooming in on the map must not clip the terrain
                    cam.near, cam.far = size / 1000, dist * 3 + size
                else:
                    pos, look = self.view_3d()
                    cam.fov = math.radians(self.FOV_3D_DEG)
                    cam.near, cam.far = size / 1000, size * 20
                cam.up_direction = (0.0, 0.0, 1.0)
                cam.look_at = look
                cam.position = pos
                cam.look_at = look
