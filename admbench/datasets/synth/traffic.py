"""Actor kinematics: every actor of a batch of scenes moves along a precomputed route, in numpy.

Why routes: a route is a random walk through the lane graph (a random exit at every junction, an
occasional lane change on multi-lane roads) resampled every 0.5 m, so an actor is just
(route, arc length s(t)) and positions for all actors and all 50 steps of hundreds of scenes come
from one fancy-indexing interpolation. Many routes share a lane and then part at a junction, so
the future of an actor approaching a fork is genuinely multimodal.

The time axis is a parameter (``num_steps``, ``present``): Argoverse 1 scenes are 50 steps with
the present at 19 (the defaults, unchanged bit for bit); the Argoverse 2 writer asks for 110 steps
with the present at 49 on uniform 10 Hz timestamps, from a library of longer routes
(:data:`AV2_ROUTES`) so that 5 s of history and 6 s of future fit on a route.

Speeds are smooth closed-form profiles (cruise with slow random acceleration, brake to a stop,
pull away from a stop line, parked), capped by a curvature speed limit that is itself smoothed so
braking into a turn stays below ~2.5 m/s^2. Arc length is the trapezoid integral of speed over
the scene's real, jittered timestamps, so positions and timestamps agree the way logs do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admbench.datasets.synth.routes import DS, V_MAX, RouteLibrary
from admbench.scene.contract import NUM_HISTORY, NUM_STEPS

PRESENT = NUM_HISTORY - 1  # index of the last observed step
MIN_GAP = 3.0  # m between the centres of two tracked actors
AV_TRIES = 8  # candidate places tried for the AV
AV, AGENT, OTHERS = 0, 1, 2  # object type codes (index into admbench.scene.OBJECT_TYPES)
M_CRUISE, M_STOP, M_START, M_PARKED = 0, 1, 2, 3


@dataclass
class SceneBatch:
    """B simulated scenes of one city; actors are flat, grouped by scene, in CSV row order.

    Actor ``a`` belongs to scene ``scene[a]`` and sits in slot ``slot[a]`` (0 = the AV); rows of
    one timestamp are written in slot order, timestamps in time order.
    """

    city: str
    timestamps: np.ndarray  # float64 [B, 50]
    scene: np.ndarray  # int64 [A]
    slot: np.ndarray  # int64 [A]
    kind: np.ndarray  # int8 [A]: AV / AGENT / OTHERS
    track_num: np.ndarray  # int64 [A]: the number in the track id (AV = 0)
    positions: np.ndarray  # float64 [A, 50, 2], city frame, tracking noise included
    clean: np.ndarray  # float64 [A, 50, 2], the same without noise
    valid: np.ndarray  # bool [A, 50]: a CSV row exists
    route: np.ndarray  # int64 [A]
    arc: np.ndarray  # float64 [A, 50]: arc length along the route
    speed: np.ndarray  # float64 [A, 50]
    mode: np.ndarray  # int8 [A]
    agent: np.ndarray  # int64 [B]: actor index of each scene's AGENT
    agent_fork: np.ndarray  # bool [B]: the AGENT's future passes a junction entry with >= 2 exits

    @property
    def num_scenes(self) -> int:
        return len(self.timestamps)


def _timestamps(rng: np.random.Generator, b: int, num_steps: int = NUM_STEPS, uniform: bool = False) -> np.ndarray:
    """Log-like float seconds: ~10 Hz with +-12 ms jitter and, in some scenes, dropped frames (AV1);
    ``uniform``: exactly 10 Hz, as AV2 stores time (start, end and a count)."""
    if uniform:
        t0 = rng.uniform(315_966_000.0, 315_985_000.0, b)
        return t0[:, None] + 0.1 * np.arange(num_steps)[None, :]
    dt = 0.1 + rng.uniform(-0.012, 0.012, (b, num_steps - 1))
    gappy = rng.random(b) < 0.2  # about the real share of scenes with a gap over 0.15 s
    where = rng.integers(0, num_steps - 1, b)
    dt[np.arange(b), where] += np.where(gappy, 0.1 * rng.integers(1, 4, b), 0.0)
    t0 = rng.uniform(315_966_000.0, 315_985_000.0, b)
    return t0[:, None] + np.concatenate([np.zeros((b, 1)), np.cumsum(dt, axis=1)], axis=1)


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _travel(v: np.ndarray, tau: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """Arc travelled since step ``anchor`` (negative before it), trapezoid over real timestamps."""
    seg = v[:, 1:] + v[:, :-1]
    seg *= 0.5 * np.diff(tau, axis=-1)
    cum = np.empty_like(v)
    cum[:, 0] = 0.0
    np.cumsum(seg, axis=1, out=cum[:, 1:])
    cum -= cum[np.arange(len(v)), anchor][:, None]
    return cum


def _stop_remaining(u: np.ndarray) -> np.ndarray:
    """Fraction of v0*T still to travel at normalised time u of a smoothstep stop (0.5 at u=0)."""
    uc = np.clip(u, 0.0, 1.0)
    return np.where(u < 0, 0.5 - u, 0.5 - uc + uc**3 - 0.5 * uc**4)


def _start_done(u: np.ndarray) -> np.ndarray:
    """Fraction of vt*T travelled at normalised time u of a smoothstep pull-away."""
    uc = np.clip(u, 0.0, 1.0)
    return np.where(u > 1, 0.5 + (u - 1), uc**3 - 0.5 * uc**4)


def _integrate(
    lib: RouteLibrary, route: np.ndarray, base: np.ndarray, anchor: np.ndarray, vd: np.ndarray, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Step arc length forward and backward from ``anchor`` (where s = ``base``), one step at a time.

    The speed is min(desired, curvature cap at the current place); because the cap is smoothed in
    v^2 per metre, the capped speed changes by at most ~A_LONG per second, as a driver's would.
    Trapezoid steps over the scene's real timestamps.
    """
    s = base[:, None] + _travel(vd, tau, anchor)
    v = vd.copy()
    binds = (lib.speed_cap(route[:, None], s) < vd).any(axis=1)
    idx = np.flatnonzero(binds)
    if len(idx) == 0:
        return v, s
    route, base, anchor, vdt, taut = route[idx], base[idx], anchor[idx], vd[idx].T.copy(), tau[idx].T.copy()
    nt, na = vdt.shape
    st = np.zeros((nt, na))
    vt = np.zeros((nt, na))
    cols = np.arange(na)
    st[anchor, cols] = base
    vt[anchor, cols] = np.minimum(vdt[anchor, cols], lib.speed_cap(route, base))
    for k in range(int(anchor.min()), nt - 1):  # forward from the anchor
        dt = taut[k + 1] - taut[k]
        guess = np.minimum(vdt[k + 1], lib.speed_cap(route, st[k] + vt[k] * dt))
        go = k >= anchor
        st[k + 1] = np.where(go, st[k] + 0.5 * (vt[k] + guess) * dt, st[k + 1])
        vt[k + 1] = np.where(go, guess, vt[k + 1])
    for k in range(int(anchor.max()), 0, -1):  # backward from the anchor
        dt = taut[k] - taut[k - 1]
        guess = np.minimum(vdt[k - 1], lib.speed_cap(route, st[k] - vt[k] * dt))
        back = k <= anchor
        st[k - 1] = np.where(back, st[k] - 0.5 * (vt[k] + guess) * dt, st[k - 1])
        vt[k - 1] = np.where(back, guess, vt[k - 1])
    v[idx], s[idx] = vt.T, st.T
    return v, s


def _conflicts(clean: np.ndarray, valid: np.ndarray, kind: np.ndarray, slot: np.ndarray,
               scene: np.ndarray) -> np.ndarray:
    """OTHERS that would pass through a higher-priority actor of their scene: bool [A].

    There is no interaction model, so two routes can put two cars in one place; such an actor is
    dropped instead. It is dropped when it comes within MIN_GAP of the AV, the AGENT or an
    OTHERS of a lower slot, at one of 16 evenly spread steps where both are tracked.

    Candidate pairs come from a sort-and-sweep over the x extents of the tracks (scenes kept
    apart by a large x offset), are pruned by y extents and by boxes over four windows,
    and only the survivors are compared step by step.
    """
    na = len(kind)
    sub = np.round(np.linspace(0, clean.shape[1] - 1, 16)).astype(np.int64)  # 16 steps spread over the scene
    x = clean[:, sub, 0].astype(np.float32)  # [A, 16]; float32 is ample for a 3 m test
    y = clean[:, sub, 1].astype(np.float32)
    seen = np.ascontiguousarray(valid[:, sub])
    big = np.float32(1e9)
    wx, wy, wv = x.reshape(na, 4, 4), y.reshape(na, 4, 4), seen.reshape(na, 4, 4)
    lo_x, hi_x = np.where(wv, wx, big).min(2) - MIN_GAP, np.where(wv, wx, -big).max(2)
    lo_y, hi_y = np.where(wv, wy, big).min(2) - MIN_GAP, np.where(wv, wy, -big).max(2)
    gx0, gx1, gy0, gy1 = lo_x.min(1), hi_x.max(1), lo_y.min(1), hi_y.max(1)
    shift = scene * 1e5  # city x is well below 1e5 m; float64 sums keep scenes apart
    order = np.argsort(gx0 + shift, kind="stable")
    start = (gx0 + shift)[order]
    end = np.searchsorted(start, (gx1 + shift)[order], side="right")  # overlaps in x: ranks (r, end)
    count = np.maximum(end - np.arange(na) - 1, 0)
    r = np.repeat(np.arange(na), count)
    q = r + 1 + (np.arange(len(r)) - np.repeat(np.cumsum(count) - count, count))
    i, j = order[r], order[q]
    near = (gy0[i] <= gy1[j]) & (gy0[j] <= gy1[i])
    i, j = i[near], j[near]
    near = ((lo_x[i] <= hi_x[j]) & (lo_x[j] <= hi_x[i]) & (lo_y[i] <= hi_y[j]) & (lo_y[j] <= hi_y[i])).any(axis=1)
    i, j = i[near], j[near]
    prio = np.where(kind == OTHERS, slot, -1)  # AV and AGENT first, then OTHERS by slot
    out = np.zeros(na, dtype=bool)
    for lo in range(0, len(i), 200_000):  # bounded memory
        a, b = i[lo : lo + 200_000], j[lo : lo + 200_000]
        dx, dy = x[a] - x[b], y[a] - y[b]
        hit = ((dx * dx + dy * dy < MIN_GAP**2) & seen[a] & seen[b]).any(axis=1)
        out[np.where(prio[a] > prio[b], a, b)[hit]] = True
    return out & (kind == OTHERS)


def simulate_batch(lib: RouteLibrary, rng: np.random.Generator, b: int, noise: float = 0.06, *,
                   num_steps: int = NUM_STEPS, present: int = PRESENT, uniform_time: bool = False) -> SceneBatch:
    """Simulate ``b`` scenes of ``lib``'s city: AGENT at a fork, AV nearby, OTHERS around the AV.
    ``num_steps`` timestamps with the present at step ``present`` (AV1 defaults: 50, 19)."""
    ts = _timestamps(rng, b, num_steps, uniform_time)
    tau_s = ts - ts[:, present : present + 1]  # [B, T], 0 at the present
    n_tracks = np.clip(np.round(rng.lognormal(np.log(54.0), 0.6, b)), 6, 200).astype(np.int64)
    first = np.concatenate([[0], np.cumsum(n_tracks)[:-1]])
    na = int(n_tracks.sum())
    scene = np.repeat(np.arange(b), n_tracks)
    slot = np.arange(na) - first[scene]
    agent = first + 1 + np.floor(rng.random(b) * (n_tracks - 1)).astype(np.int64)
    kind = np.full(na, OTHERS, dtype=np.int8)
    kind[first] = AV
    kind[agent] = AGENT
    tau = tau_s[scene]  # [A, T]

    # --- per-actor kinematic parameters ---------------------------------------------------------
    u = rng.random(na)
    mode = np.where(u < 0.72, M_CRUISE, np.where(u < 0.80, M_STOP, np.where(u < 0.86, M_START, M_PARKED)))
    ua = rng.random(b)
    mode[agent] = np.where(ua < 0.6, M_CRUISE, np.where(ua < 0.82, M_STOP, M_START))
    mode[first] = np.where(mode[first] == M_PARKED, M_CRUISE, mode[first])
    mode = mode.astype(np.int8)
    v0 = rng.uniform(1.0, 15.0, na)
    v0[agent] = rng.uniform(2.5, 16.0, b)
    a0 = rng.uniform(-0.5, 0.5, na)
    amp = rng.uniform(0.0, 0.8, na)
    omega = 2 * np.pi / rng.uniform(4.0, 10.0, na)
    phi = rng.uniform(0, 2 * np.pi, na)
    t_brake = np.maximum(rng.uniform(2.0, 3.6, na), v0 / 3.0)  # peak decel 1.5 v0/T <= 4.5
    tau_b = rng.uniform(-1.5, 2.4, na)
    t_pull = np.maximum(rng.uniform(2.5, 4.5, na), 1.5 * v0 / 3.0)
    tau_p = rng.uniform(-1.5, 1.5, na)

    v = np.zeros((na, num_steps))
    sel = mode == M_CRUISE
    t = tau[sel]
    v[sel] = v0[sel, None] + a0[sel, None] * t + amp[sel, None] * (
        np.sin(omega[sel, None] * t + phi[sel, None]) - np.sin(phi[sel, None])
    )
    sel = mode == M_STOP
    v[sel] = v0[sel, None] * (1.0 - _smoothstep((tau[sel] - tau_b[sel, None]) / t_brake[sel, None]))
    sel = mode == M_START
    v[sel] = v0[sel, None] * _smoothstep((tau[sel] - tau_p[sel, None]) / t_pull[sel, None])
    np.clip(v, 0.0, V_MAX, out=v)

    # --- places: AGENT at a fork, AV near the AGENT, OTHERS near the AV ---------------------------
    route = np.zeros(na, dtype=np.int64)
    base_arc = np.zeros(na)
    anchor = np.full(na, present, dtype=np.int64)
    f = rng.integers(0, len(lib.fork_route), b)
    route[agent] = lib.fork_route[f]
    fork_arc = lib.fork_arc[f]
    am = mode[agent]
    gap = rng.uniform(1.0, 4.0, b)
    fut = _travel(v[agent], tau_s, np.full(b, present))[:, -1]
    ahead = np.where(rng.random(b) < 0.85, rng.uniform(0.0, 0.85, b) * fut, -rng.uniform(0.0, 4.0, b))
    agent_arc = np.where(am == M_CRUISE, fork_arc - ahead, 0.0)
    # brake so that the car comes to rest `gap` before the junction entry (anchored at the last step)
    u_end = (tau_s[:, -1] - tau_b[agent]) / t_brake[agent]
    rest = v0[agent] * t_brake[agent] * _stop_remaining(u_end)
    agent_arc = np.where(am == M_STOP, fork_arc - gap - rest, agent_arc)
    # pull away from rest `gap` before the entry (anchored at the first step)
    u_0 = (tau_s[:, 0] - tau_p[agent]) / t_pull[agent]
    done = v0[agent] * t_pull[agent] * _start_done(u_0)
    agent_arc = np.where(am == M_START, fork_arc - gap + done, agent_arc)
    base_arc[agent] = agent_arc
    anchor[agent] = np.where(am == M_STOP, num_steps - 1, np.where(am == M_START, 0, present))
    agent_xy = lib.position(route[agent][:, None], agent_arc[:, None] + _travel(v[agent], tau_s, anchor[agent]))
    agent_now = agent_xy[:, present]

    # the AV: one of AV_TRIES candidate places near the AGENT whose (uncapped) track keeps 5 m
    # from the AGENT's; the AV and the AGENT are never dropped, so they must not collide
    _, cand_r, cand_s = lib.sample_near(rng, np.repeat(agent_now, AV_TRIES, axis=0), np.ones(b * AV_TRIES, np.int64))
    cand_r, cand_s = cand_r.reshape(b, AV_TRIES), cand_s.reshape(b, AV_TRIES)
    av_travel = _travel(v[first], tau_s, np.full(b, present))
    cand_xy = lib.position(cand_r[..., None], cand_s[..., None] + av_travel[:, None, :])  # [B, K, T, 2]
    clearance = np.linalg.norm(cand_xy - agent_xy[:, None], axis=-1).min(axis=-1)  # [B, K]
    clear = clearance > 5.0
    # among the clear ones, the one nearest a log-normal target distance (real median ~24 m)
    target = rng.lognormal(np.log(24.0), 0.6, b)
    now_gap = np.linalg.norm(cand_xy[:, :, present] - agent_now[:, None], axis=-1)
    score = np.where(clear, np.abs(now_gap - target[:, None]), np.inf)
    pick = np.where(clear.any(axis=1), score.argmin(axis=1), clearance.argmax(axis=1))
    av_r, av_s = cand_r[np.arange(b), pick], cand_s[np.arange(b), pick]
    route[first], base_arc[first] = av_r, av_s
    av_now = lib.position(av_r, av_s)
    others = kind == OTHERS
    _, o_r, o_s = lib.sample_near(rng, av_now, n_tracks - 2)
    route[others], base_arc[others] = o_r, o_s

    # --- arc length: integrate from each actor's anchor step, speed capped by the curve ahead -------
    v, s = _integrate(lib, route, base_arc, anchor, v, tau)
    clean = lib.position(route[:, None], s)

    # parked cars stand at the kerb, 3.0-3.6 m right of the lane
    parked = np.flatnonzero(mode == M_PARKED)
    if len(parked):
        tangent = lib.position(route[parked, None], s[parked] + DS) - clean[parked]
        tangent /= np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-9)
        right = np.stack([tangent[..., 1], -tangent[..., 0]], axis=-1)
        clean[parked] += right * rng.uniform(3.0, 3.6, len(parked))[:, None, None]

    # --- which rows exist -------------------------------------------------------------------------
    on_route = (s >= 0.0) & (s <= (lib.xy.shape[1] - 1) * DS)
    rel = clean - clean[first][scene]
    seen = np.hypot(rel[..., 0], rel[..., 1]) <= rng.uniform(45.0, 85.0, na)[:, None]
    steps = np.arange(num_steps)[None, :]
    # like real logs, most OTHERS are tracked for part of the scene only: enter late, leave early, or both
    cut = rng.random(na)[:, None]
    k_in = rng.integers(1, num_steps - 5, na)[:, None]
    k_len = (2 + (num_steps - 4) * rng.random(na) ** 2).astype(np.int64)[:, None]  # skewed short, like real tracks
    window = np.where(cut < 0.22, True, (steps >= np.where(cut < 0.5, 0, k_in)) & (steps < np.where(cut < 0.5, k_len, np.where(cut < 0.78, k_in + k_len, num_steps))))
    h0 = rng.integers(0, num_steps - 6, na)[:, None]
    holes = (rng.random(na) < 0.05)[:, None] & (steps >= h0) & (steps < h0 + rng.integers(2, 7, na)[:, None])
    valid = on_route & seen & window & ~holes
    valid[kind != OTHERS] = True
    keep = valid.sum(axis=1) >= 3
    cand = np.flatnonzero(keep)
    keep[cand[_conflicts(clean[cand], valid[cand], kind[cand], slot[cand], scene[cand])]] = False

    # tracking noise like the real logs, drawn for the written rows only: a few cm for everyone but
    # the (well-localised) AV, with occasional larger detector jumps
    valid &= keep[:, None]
    per_actor = valid.sum(axis=1)
    sigma = np.repeat(np.where(kind == AV, 0.004, noise), per_actor)  # boolean-mask order is actor-major
    sigma = np.where((rng.random(len(sigma)) < 0.03) & (np.repeat(kind, per_actor) != AV), 5 * noise, sigma)
    jitter = np.zeros_like(clean)
    jitter[valid] = rng.standard_normal((len(sigma), 2)) * sigma[:, None]
    positions = clean + jitter

    # track ids: per-scene counters like the real logs (AV is 0)
    num = rng.integers(1_000, 900_000, b)[scene] + 3 * slot + rng.integers(1, 4, na)
    num[first] = 0

    # does the AGENT's future pass a fork (a junction entry with >= 2 exits) between steps 19 and 49?
    sa = s[agent]
    ra = route[agent]
    agent_fork = (lib.is_fork[ra] & (lib.stops[ra] > sa[:, present, None]) & (lib.stops[ra] <= sa[:, -1, None])).any(axis=1)

    idx = np.flatnonzero(keep)
    remap = np.cumsum(keep) - 1
    return SceneBatch(
        city=lib.net.city, timestamps=ts, scene=scene[idx], slot=slot[idx], kind=kind[idx],
        track_num=num[idx].astype(np.int64), positions=positions[idx], clean=clean[idx], valid=valid[idx],
        route=route[idx], arc=s[idx], speed=v[idx], mode=mode[idx], agent=remap[agent], agent_fork=agent_fork,
    )
