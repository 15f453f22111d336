"""The compiled time-stepping kernel of :mod:`gisslip.thermal.model` (numba, one case per thread).

Each case marches its own sols until the periodic state of the model notes is reached.
The physics is documented in :mod:`gisslip.thermal.model`; this module holds only the loop.

CO2 frost (when ``frost_on``): the surface cannot fall below the frost point ``t_frost``.
While frost is on the ground (or the bare-ground balance would go below the frost point)
the surface is held at ``t_frost`` and the net surface energy condenses or sublimates frost
at ``latent`` J/kg. Frost-covered ground absorbs sunlight with the albedo
``a_f + (A - a_f) exp(-M / scale)``, emits with ``femis`` over the whole hemisphere and
absorbs the sky's share of the sky IR with ``femis`` (KRC's slope rule, tday8.f FEMIT and
FAC6F); the atmosphere takes the soil's emission, frosted or not (tday8.f HEATA). With
``season_albedo`` 1 a sol that begins frosted has the frost albedo all sol (``q_inc_f``,
``q_atm_f``: its sunlight on the slope and in the atmosphere; KRC's season rule); with 2
(a march that is one of KRC's seasons, ``FrostConfig(start="krc")``) every sol of a march
that begins frosted has it, none of one that begins bare (KRC decides it once a season,
tlats8.f 373-376, 401-404). At the
end of every sol an atmosphere colder than its saturation point ``t_sat`` snows the deficit
onto the ground (KRC's rule). None of this touches a case that never reaches the frost point,
so frost-free results are bit-for-bit those of the frost-free kernel.

With ``krc_n2`` > 0 (seasonal mode's KRC loop) the kernel also loses the ground heat KRC's
explicit step of ``period / krc_n2`` loses at a frost jump (docs/thermal.md, *Seasons*):
after an end-of-sol snowfall on bare ground, the first layer's flux across the jump to the
frost point; at a season's start, the whole of the first step's flux to the start surface;
at frost-out, the energy beyond the frost of one KRC step (of a longer step's, only that
share: the rest stays in the first layer). ``krc_n2`` = 0 leaves the kernel as it was.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["march", "MODE_EQUILIBRIUM", "MODE_FROST_POINT", "MODE_SEASON", "MODE_KRC_FIRST"]

#: Spin-up modes of :func:`march`: start at the radiative equilibrium with the sol-mean reset
#: (the default); start at the frost point (frost sols marched plainly); continue plainly
#: from ``state``, storing the state at every midnight in ``mid_out`` (one season of KRC's
#: spin-up, ``FrostConfig(start="krc")``), for ``max_sols`` sols or fewer: from the third sol
#: on it stops where KRC's season test would (``tday8.f`` 908-917: the day after the RMS
#: midnight change of Ts and the layers falls to ``KRC_DTMAX_K`` or stops falling, and that
#: day's change is no larger; at sol ``max_sols`` - 1 at the latest, KRC's N3 - 1), so with
#: ``max_sols`` <= 3 exactly ``max_sols`` sols; or KRC's first season (``tlats8.f`` 669-689,
#: ``tday8.f`` 640-938): isothermal at KRC's TEQUIL (the sol-mean radiative equilibrium
#: without the sky fraction, at least the frost point; Ta at the atmosphere's equilibrium,
#: no frost), the first sol from three quarters of the sol on, KRC's season test, and from
#: the end of sol ``KRC_NRSET`` + 1 on (not on a sol that begins the last day) every layer's
#: sol-mean set to the sol-mean Ts, with no energy step; midnights stored before the reset.
MODE_EQUILIBRIUM = 0
MODE_FROST_POINT = 1
MODE_SEASON = 2
MODE_KRC_FIRST = 3

_SIGMA = 5.670367e-8
# Frost-mass periodicity tolerance, kg m^-2 (0.001 is the precision KRC prints).
_MASS_TOL = 1e-3
#: KRC's season test (DTMAX, K; DDT, the relative change of DTM that counts as stopped).
KRC_DTMAX_K = 0.1
KRC_DDT = 0.002
#: KRC's NRSET: the first season resets the layer means from the end of the sol after this.
KRC_NRSET = 3


@numba.njit(cache=True, fastmath=False, inline="always")
def _surface_newton(rhs, kk, E, x):
    """Solve rhs - kk x - E x^4 = 0 for x (Newton from ``x``)."""
    for _ in range(20):
        x3 = x * x * x
        phi = rhs - kk * x - E * x3 * x
        dx = phi / (kk + 4.0 * E * x3)
        x += dx
        if abs(dx) < 1e-7:
            break
    return x


@numba.njit(cache=True, fastmath=False, inline="always")
def _sol_means(q_sol, q_atm):
    """Sol means of the surface's absorbed sunlight and the atmosphere's solar heating."""
    n_step = q_sol.shape[0]
    qs_mean = 0.0
    qa_mean = 0.0
    for n in range(n_step):
        qs_mean += q_sol[n]
        qa_mean += q_atm[n]
    return qs_mean / n_step, qa_mean / n_step


@numba.njit(cache=True, fastmath=False, inline="always")
def _start_state(q_sol, q_atm, E, eps, bt, tf, frost_on, cold_start):
    """Start temperatures (surface and column, atmosphere): the radiative equilibrium of the
    sol-mean fluxes, or the frost point (``cold_start``, or no sunlight all sol)."""
    qs_mean, qa_mean = _sol_means(q_sol, q_atm)
    t4 = (qs_mean + E * qa_mean / (2.0 * _SIGMA)) / (E * (1.0 - 0.5 * bt * eps))
    t0 = t4 ** 0.25
    # No sunlight all sol (polar night) has a 0 K equilibrium: start at the frost point
    # (or a cold floor without frost) so the march stays finite.
    floor = tf if frost_on else 50.0
    if not t0 > floor or (cold_start and frost_on):
        t0 = floor
        t4 = t0 ** 4
    if bt > 1e-9:
        ta = ((qa_mean / (bt * _SIGMA) + eps * t4) / 2.0) ** 0.25
    else:
        ta = t0 * (eps / 2.0) ** 0.25
    return t0, ta


@numba.njit(cache=True, fastmath=False, inline="always")
def _krc_start(q_sol, q_atm, eps, bt, tf, frost_on, qs_krc):
    """KRC's first-season start (tlats8.f 623-647, 689): TEQUIL from the sol-mean absorbed
    sunlight and the atmosphere's solar heating, with no sky fraction, at least the frost
    point; Ta the atmosphere's radiative equilibrium (not raised with TEQUIL). The
    atmosphere's solar term is the sol-mean heating over beta, or ``qs_krc`` where that is
    >= 0: KRC's small-opacity limit TAUD S / pi, which its test ``TAUD.LT .01D0`` (fixed
    form: TAUD .LT. 01D0, i.e. 1.0) takes for every TAUD below 1 (tlats8.f 638-642)."""
    avei, aveh = _sol_means(q_sol, q_atm)
    if bt > 1e-9:
        qs = qs_krc if qs_krc >= 0.0 else aveh / bt
        taeq4 = (qs + avei) / (_SIGMA * (2.0 - eps * bt))
    else:
        taeq4 = 0.0
    tseq4 = bt * taeq4 + avei / (_SIGMA * eps)
    t0 = max(tseq4, 1.0e4) ** 0.25
    if frost_on and t0 < tf:
        t0 = tf
    ta = taeq4 ** 0.25 if bt > 1e-9 else t0 * (eps / 2.0) ** 0.25
    return t0, ta


@numba.njit(cache=True, fastmath=False, inline="always")
def _energy_newton(fg, fa, E, eps, bt, ts3, ta3):
    """Shifts (dTs, dTa) that cancel the column's heat gain ``fg`` and the atmosphere's ``fa``
    over a sol (W m^-2), against their radiative derivatives (sol means of Ts^3, Ta^3)."""
    j11 = -4.0 * E * ts3
    j12 = 4.0 * E * bt * ta3
    j21 = 4.0 * bt * _SIGMA * eps * ts3
    j22 = -8.0 * bt * _SIGMA * ta3
    if bt > 1e-9:
        det = j11 * j22 - j12 * j21
        return -(j22 * fg - j12 * fa) / det, -(-j21 * fg + j11 * fa) / det
    return -fg / j11, 0.0


@numba.njit(cache=True, fastmath=False, inline="always")
def _store_state(out, ic, k, T, ts, ta, mass):
    """Store the layers, Ts, Ta and frost mass as ``out[ic, k, :]``."""
    n_lay = T.shape[0]
    for i in range(n_lay):
        out[ic, k, i] = T[i]
    out[ic, k, n_lay] = ts
    out[ic, k, n_lay + 1] = ta
    out[ic, k, n_lay + 2] = mass


@numba.njit(cache=True, fastmath=False, parallel=True)
def march(  # long: each case's whole spin-up is one compiled loop nest, its per-step state kept in locals
        surf_k, emis_sky, emis, beta, atm_cap, q_geo_nd, q_sol, q_atm, h, d, xc, f_elim, inv_den, c_theta,
        c_expl, dt, period, tol, max_sols, albedo, t_frost, t_sat, frost_on, frost_albedo, frost_emis,
        frost_scale, latent, season_albedo, q_inc_f, q_atm_f, krc_n2, krc_qs, mode, state, ts_out, ta_out, dir_out,
        net_out, nsol_out, conv_out, frost_out, mid_out):
    n_case = surf_k.shape[0]
    n_step = q_sol.shape[1]
    n_lay = h.shape[0]
    for ic in numba.prange(n_case):
        K = surf_k[ic]
        E = emis_sky[ic]
        eps = emis[ic]
        fe = frost_emis[ic]
        af = frost_albedo[ic]
        E_f = fe * E / eps  # frost's absorption of sky IR: femis x sky fraction x sigma
        out_f = fe * _SIGMA * t_frost[ic] ** 4  # frost emission over the whole hemisphere (KRC)
        bt = beta[ic]
        cap = atm_cap[ic]
        qg = q_geo_nd[ic]
        tf = t_frost[ic]
        alb = albedo[ic]
        bare_abs = 1.0 - alb
        grad = qg * period / np.pi  # periodic mean dT/dx, K per skin depth
        cold_start = mode == MODE_FROST_POINT
        krc_first = mode == MODE_KRC_FIRST
        krc = krc_n2 > 0  # KRC's heat losses at its frost steps, for its step of P / krc_n2
        c_krc = np.pi / krc_n2 if krc else 0.0
        pending = 0.0  # the heat KRC's next step draws after an end-of-sol snowfall
        season = mode == MODE_SEASON or krc_first  # KRC's season test, midnights stored
        plain = season  # no periodic mean reset or energy step (KRC's first-season reset below)
        if krc_first:
            t0, ta = _krc_start(q_sol[ic], q_atm[ic], eps, bt, tf, frost_on, krc_qs[ic])
        else:
            t0, ta = _start_state(q_sol[ic], q_atm[ic], E, eps, bt, tf, frost_on, cold_start)
        c_lower = np.empty(n_lay)  # c_theta / d_{i+1}: the coupling to the layer below
        for i in range(n_lay - 1):
            c_lower[i] = c_theta / d[i + 1]
        T = np.empty(n_lay)
        T_start = np.empty(n_lay)
        T_mid = np.empty(n_lay)  # the last midnight before any reset (KRC's TT1)
        m = np.empty(n_lay)
        e = np.empty(n_lay)
        r = np.empty(n_lay)
        for i in range(n_lay):
            T[i] = t0
        ts = t0
        mass = 0.0
        if mode == MODE_SEASON:
            for i in range(n_lay):
                T[i] = state[ic, i]
            ts = state[ic, n_lay]
            ta = state[ic, n_lay + 1]
            mass = state[ic, n_lay + 2]
            if frost_on and mass > 0.0:
                ts = tf
        # season_albedo 2: KRC's own season loop decides the albedo once, from the frost the
        # season begins with (tlats8.f 373-376, 401-404: EFROST = FROST4), for all its sols
        fa_season = season_albedo == 2 and frost_on and mass > 0.0
        if season:
            _store_state(mid_out, ic, 0, T, ts, ta, mass)
        for i in range(n_lay):
            T_mid[i] = T[i]
        ts_mid = ts
        converged = False
        n_done = 0
        last_day = False
        krc_done = False
        lreset = False  # KRC's LRESET: this sol's layer means reset the column at its end
        dtm_prev = -1.0
        # KRC's first season starts its first day at three quarters of the sol (JJO)
        n_first = (3 * n_step) // 4 if krc_first and max_sols > 3 else 0
        for sol in range(max_sols):
            if last_day:
                lreset = False
            for i in range(n_lay):
                T_start[i] = T[i]
                m[i] = 0.0
            ta_start = ta
            mass_start = mass
            ms = 0.0
            ts3 = 0.0
            ta3 = 0.0
            net = 0.0
            frost_steps = 0
            # KRC's season albedo (FrostConfig(bare_albedo="krc")): a sol that begins frosted
            # has the frost albedo for its bare ground and sunlight all sol (1); in KRC's
            # season loop (2), every sol of a season that began frosted.
            if season_albedo == 2:
                fa_sol = fa_season
            else:
                fa_sol = season_albedo == 1 and frost_on and mass > 0.0
            if fa_sol:
                qs_row = q_inc_f[ic]
                qa_row = q_atm_f[ic]
                bare_scale = 1.0 - af
            else:
                qs_row = q_sol[ic]
                qa_row = q_atm[ic]
                bare_scale = 1.0  # exact: frost-free cases are bit-for-bit as before
            n0 = n_first if sol == 0 else 0
            for n in range(n0, n_step):
                q_bare = bare_scale * qs_row[n]
                q_a = qa_row[n]
                # Right-hand side: explicit part of the theta scheme. Each interface's
                # gradient is computed once and used by the layers on both sides.
                q_up = (ts - T[0]) / d[0]
                q_top = q_up
                for i in range(n_lay - 1):
                    q_dn = (T[i] - T[i + 1]) / d[i + 1]
                    r[i] = h[i] * T[i] + c_expl * (q_up - q_dn)
                    q_up = q_dn
                r[n_lay - 1] = h[n_lay - 1] * T[n_lay - 1] + c_expl * q_up + qg * dt
                if krc:
                    if n == n0 and sol == 0 and mode == MODE_SEASON:
                        # KRC's first step of a season takes the whole of the first layer's
                        # flux to the season's start surface with its own step (a frosted
                        # start: Ts at the frost point); the theta scheme takes its share.
                        r[0] += (c_krc - c_expl) * q_top
                    r[0] -= pending
                    pending = 0.0
                # Bottom-up elimination with the shared coefficients: T_i = e_i + f_i T_{i-1}.
                e[n_lay - 1] = r[n_lay - 1] * inv_den[n_lay - 1]
                for i in range(n_lay - 2, -1, -1):
                    e[i] = (r[i] + c_lower[i] * e[i + 1]) * inv_den[i]
                kk = K * (1.0 - f_elim[0])
                ta4 = ta ** 4
                frosted = False
                extra = 0.0
                if frost_on and mass > 0.0:
                    frosted = True
                else:
                    # Surface balance at the end of the step, Newton on the scalar Ts.
                    down = E * bt * ta4
                    ts_new = _surface_newton(q_bare + down + K * e[0], kk, E, ts)
                    frosted = frost_on and ts_new < tf
                if frosted:
                    # Held at the frost point; the energy left over condenses or sublimates.
                    a_eff = af + (alb - af) * np.exp(-mass / frost_scale)
                    if fa_sol:
                        q_s = qs_row[n] * (1.0 - a_eff)
                    else:
                        q_s = q_sol[ic, n] * (1.0 - a_eff) / bare_abs if bare_abs > 0.0 else 0.0
                    down = E_f * bt * ta4
                    out = out_f
                    q_net = q_s + down + K * e[0] - kk * tf - out
                    left = mass - q_net * dt / latent
                    if krc and left < 0.0:
                        # The energy beyond the frost: KRC's step of P / krc_n2 loses it
                        # (tday8.f 775); of a longer step's, only that share is lost, the rest
                        # is the first layer's (so the loss does not grow with the step).
                        back = -left * latent * (1.0 - n_step / krc_n2)  # J m^-2
                        extra = back * np.pi / (K * d[0] * h[0] * period)  # K: over its heat capacity
                    mass = max(left, 0.0)
                    ts_new = tf
                    frost_steps += 1
                    net += q_s + down - out
                else:
                    net += q_bare + down - E * ts_new ** 4
                T[0] = e[0] + f_elim[0] * ts_new
                m[0] += T[0]
                for i in range(1, n_lay):
                    T[i] = e[i] + f_elim[i] * T[i - 1]
                    m[i] += T[i]  # sol means of the layers
                T[0] += extra
                # Atmosphere: explicit Euler with the new surface and the old Ta.
                if bt > 1e-9:
                    ta_new = ta + dt / cap * (q_a + bt * _SIGMA
                                              * (eps * ts_new ** 4 - 2.0 * ta4))
                else:
                    ta_new = ta
                ts_out[ic, n] = ts_new
                ta_out[ic, n] = ta_new
                dir_out[ic, n] = bt * _SIGMA * ta4
                frost_out[ic, n] = mass
                ts = ts_new
                ta = ta_new
                ms += ts
                ts3 += ts * ts * ts
                ta3 += ta * ta * ta
            snow = frost_on and ta < t_sat[ic]
            if snow:
                # End-of-sol snowfall: the supersaturated atmosphere condenses onto the ground.
                if krc and mass <= 0.0:
                    # KRC sets bare ground to the frost point after the sol's last step, and
                    # its next explicit step draws the first layer's heat across that jump,
                    # heat no surface balance receives (tday8.f 668, 711, 764, 879): copied
                    # into the next step (the surface itself follows the frosted branch).
                    pending = c_krc * max(ts - tf, 0.0) / d[0]
                mass += (t_sat[ic] - ta) * cap / latent
                ta = t_sat[ic]
            n_done = sol + 1
            if season:
                # KRC's midnight surface is the frost point under frost, also when the sol's
                # snow has just fallen on bare ground (tday8.f 879-882, TSUR = TFNOW, then
                # TTJ(1) = TSUR, 886): its season test and stored midnights take that value.
                ts_m = tf if frost_on and mass > 0.0 else ts
                _store_state(mid_out, ic, n_done, T, ts_m, ta, mass)
                dtm = (ts_m - ts_mid) ** 2
                for i in range(n_lay):
                    dtm += (T[i] - T_mid[i]) ** 2
                    T_mid[i] = T[i]
                ts_mid = ts_m
                dtm = np.sqrt(dtm / (n_lay + 1))
                krc_done = last_day and (dtm <= dtm_prev or dtm <= KRC_DTMAX_K or n_done >= max_sols - 1)
                last_day = (((abs(1.0 - dtm / max(dtm_prev, 1e-6)) <= KRC_DDT or dtm <= KRC_DTMAX_K)
                             and n_done >= 2) or n_done == max_sols - 1)
                dtm_prev = dtm
            n_run = n_step - n0
            ms /= n_run
            ts3 /= n_run
            ta3 /= n_run
            # Periodicity residuals of the sol just computed.
            dmax = abs(ta - ta_start)
            gain = 0.0
            for i in range(n_lay):
                m[i] /= n_run
                dmax = max(dmax, abs(T[i] - T_start[i]))
                gain += h[i] * (T[i] - T_start[i])
            dts = 0.0
            dta = 0.0
            if frost_steps == 0 and not snow:
                # Column heat gain in W m^-2 (via the scaling I sqrt(P/pi) = K d_0 P / pi).
                dts, dta = _energy_newton(gain * K * d[0] / np.pi, cap * (ta - ta_start) / period,
                                          E, eps, bt, ts3, ta3)
            # Frost that lasts all sol grows without end at a fixed season (no periodic mass);
            # frost that comes and goes must return to the same midnight amount.
            mass_ok = frost_steps == n_step or abs(mass - mass_start) < _MASS_TOL
            corr = max(abs(dts), abs(dta))
            for i in range(n_lay):
                # Periodic means: Ts mean at the surface plus the geothermal gradient.
                target = ms + dts + grad * xc[i]
                corr = max(corr, abs(target - m[i]))
            net_out[ic] = net / n_run
            converged = dmax < tol and corr < tol and mass_ok  # of the sol just computed
            if converged and not season:
                break
            if krc_done:
                break  # KRC's season test (MODE_SEASON, MODE_KRC_FIRST)
            if sol == max_sols - 1:
                break
            if krc_first and not last_day:
                # KRC's first-season reset (tday8.f 921-937, DRSET = 0): each layer's sol-mean
                # to the sol's mean Ts, from the end of the sol after NRSET on.
                if lreset:
                    for i in range(n_lay):
                        T[i] += ms - m[i]
                if n_done >= KRC_NRSET:
                    lreset = True
            if plain or (cold_start and (frost_steps > 0 or snow)):
                continue  # a plain march (from the frost point or a given state): no mean reset
            for i in range(n_lay):
                T[i] += ms + dts + grad * xc[i] - m[i]
            ts += dts
            ta += dta
        nsol_out[ic] = n_done
        conv_out[ic] = converged
        for i in range(n_lay):
            state[ic, i] = T[i]
        state[ic, n_lay] = ts
        state[ic, n_lay + 1] = ta
        state[ic, n_lay + 2] = mass
