"""Time marching of the reach-avoid HJI variational inequality for goals 1 and 2 in lockstep.

Marching in time-to-go tau from V(x, 0) = max(l(x), k(x)):
    V_tau = min{0, H(x, grad V)},   V >= k      (paper eq. 7, docs/design.md section 1)
with the exact Godunov flux of the separable Hamiltonian, first-order, ENO2 or WENO5 derivatives
and forward Euler, TVD-RK2 or TVD-RK3 in time (the ``accuracy`` level), at a constant CFL-limited
step that is shortened only to land exactly on a snapshot horizon and on t_max. The time-to-reach
is recorded in the last stage of each step.

Work skipping: at a constant step a stage recomputes, per grid row, only the interval of nodes
whose stencil read a value that changed in the previous step (kernels.py explains why this is exact);
a step of another length than the previous one, and the first step of a run, compute every node.
See docs/solver.md for the scheme, the boundary treatment and the measured effect.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from brtcli.model.dynamics import Dynamics
from brtcli.model.grid import Grid
from brtcli.model.scenario import Scenario, with_overrides
from brtcli.model.sets import conflict_function, goal_function
from brtcli.solver import kernels as K

GOALS = (1, 2)

# Shu-Osher form of the TVD Runge-Kutta schemes: stage s computes
#   out = w_s * V + (1 - w_s) * (src + dt L(src)),  src = the previous stage's output (V first).
RK_WEIGHTS = {1: (0.0,), 2: (0.0, 0.5), 3: (0.0, 0.75, 1.0 / 3.0)}


@dataclass(frozen=True)
class Scheme:
    """Spatial order and time integrator of one accuracy level."""

    name: str
    space_order: int
    rk_order: int

    @property
    def ghost(self) -> int:
        return K.GHOSTS[self.space_order]

    def to_dict(self) -> dict:
        spatial = {1: "first-order upwind", 2: "ENO2", 5: "WENO5"}[self.space_order]
        temporal = {1: "forward Euler", 2: "TVD Runge-Kutta 2 (Heun)",
                    3: "TVD Runge-Kutta 3 (Shu-Osher)"}[self.rk_order]
        return {"accuracy": self.name, "flux": "exact Godunov (separable Hamiltonian)",
                "space": spatial, "time": temporal, "space_order": self.space_order,
                "rk_order": self.rk_order,
                "boundary": f"linear extrapolation, {self.ghost} ghost layers"}


SCHEMES = {"low": Scheme("low", 1, 1), "high": Scheme("high", 2, 2),
           "very_high": Scheme("very_high", 5, 3)}


@dataclass
class MarchState:
    """Everything needed to continue a computation: the checkpoint's content."""

    tau: float
    step: int
    value: dict[int, np.ndarray]  # goal -> V at tau (grid-shaped float32)
    tw: dict[int, np.ndarray]  # goal -> time-to-reach so far (grid-shaped float32, +inf unset)
    snapshots: dict[int, dict[float, np.ndarray]] = field(default_factory=dict)


@dataclass
class SolveResult:
    state: MarchState
    wall_s: float
    point_updates: int  # grid points x stages x goals actually computed in this run
    dt: float
    full_steps: int = 0  # steps that computed every node (first, and after a change of step)


def schedule(t_max: float, snapshots: tuple[float, ...], dt: float) -> list[float]:
    """The step end times: uniform dt, shortened to land exactly on every horizon."""
    events = sorted({*snapshots, t_max})
    ends, tau = [], 0.0
    for ev in events:
        while tau < ev - 1e-9:
            nxt = tau + dt
            if nxt > ev - 1e-6 * dt:
                nxt = ev
            ends.append(nxt)
            tau = nxt
    return ends


class Solver:
    """The HJI reach-avoid solver for one scenario; both goals march in lockstep.

    ``skip`` (default on) enables the exact work skipping; ``reference_flux`` evaluates the
    speed-axis Godunov flux with the general ``dynamics.godunov_term`` instead of the upwind
    form (both for tests and benchmarks; the results agree to rounding).
    """

    def __init__(self, sc: Scenario, grid: Grid | None = None, *, skip: bool = True,
                 reference_flux: bool = False):
        self.sc = sc
        self.grid = grid or Grid.from_scenario(sc)
        self.scheme = SCHEMES[sc.solver.accuracy]
        self.skip = skip
        self.reference_flux = reference_flux
        self.dyn = Dynamics.from_scenario(sc)
        self.dt = self.dyn.stable_step(self.grid, sc.solver.cfl)
        self.c_neg, self.c_pos = self.dyn.coefficient_tables(self.grid)
        pos = [0, 2]  # the kernel's upwind shortcut for position axes needs h = v p with v >= 0
        if not (np.array_equal(self.c_neg[pos], self.c_pos[pos]) and np.all(self.c_pos[pos] >= 0)):
            raise ValueError("position-axis Hamiltonian terms must be v * p with v >= 0")
        self.coef = self._coefficients()
        self.inv_dx = (1.0 / self.grid.spacing).astype(np.float32)
        self.shape = np.array(self.grid.shape, dtype=np.int64)
        self.ghost = self.scheme.ghost
        self.padded_shape = tuple(n + 2 * self.ghost for n in self.grid.shape)
        self.steps = schedule(sc.solver.t_max, sc.solver.snapshots, self.dt)
        self._levels = None

    def _coefficients(self) -> np.ndarray:
        """The kernel's coefficient table (kernels.C_* rows)."""
        n1, n3 = self.grid.shape[1], self.grid.shape[3]
        # WENO_BLOCK (>= H_BLOCK) columns of slack: the H loops read past the last node
        coef = np.zeros((K.N_COEF, max(self.grid.shape) + K.WENO_BLOCK), dtype=np.float32)
        coef[K.C_V1, :n1] = self.c_pos[0, :n1]
        coef[K.C_V2, :n3] = self.c_pos[2, :n3]
        fu, fd = self.dyn.flux_tables(self.grid)
        coef[K.C_U:K.C_U + 5, :n1] = fu
        coef[K.C_D:K.C_D + 5, :n3] = fd
        coef[K.C_REF, :n1], coef[K.C_REF + 1, :n1] = self.c_neg[1, :n1], self.c_pos[1, :n1]
        coef[K.C_REF + 2, :n3], coef[K.C_REF + 3, :n3] = self.c_neg[3, :n3], self.c_pos[3, :n3]
        return coef

    # -- set-up -------------------------------------------------------------------------------
    def level_functions(self) -> tuple[dict[int, np.ndarray], np.ndarray]:
        """Goal functions l_i and the conflict function k on the grid (float32, grid-shaped
        read-only broadcast views: the sets constrain positions only, so no dense mesh is
        ever allocated)."""
        if self._levels is None:
            ax = self.grid.axes
            s1 = ax[0][:, None, None, None]
            s2 = ax[2][None, None, :, None]
            shape = self.grid.shape

            def dense(f):
                return np.broadcast_to(f.astype(np.float32), shape)

            k = dense(conflict_function(self.sc, s1, s2))
            ls = {g: dense(goal_function(self.sc, g, s1, s2)) for g in GOALS}
            self._levels = (ls, k)
        return self._levels

    def conflict_table(self) -> np.ndarray:
        """k on the (s1, s2) plane, flat float32 (n_s1 * n_s2): what the kernel reads."""
        _, k = self.level_functions()
        return np.ascontiguousarray(k[:, 0, :, 0]).reshape(-1)

    def initial_state(self) -> MarchState:
        ls, k = self.level_functions()
        value = {g: np.maximum(ls[g], k) for g in GOALS}
        tw = {g: np.where(value[g] <= 0, np.float32(0.0), np.float32(np.inf)) for g in GOALS}
        return MarchState(tau=0.0, step=0, value=value, tw=tw, snapshots={g: {} for g in GOALS})

    def interior(self, flat: np.ndarray) -> np.ndarray:
        """The grid-node view of a flat padded array."""
        g = self.ghost
        return flat.reshape(self.padded_shape)[g:-g, g:-g, g:-g, g:-g]

    def padded_pair(self, interiors: dict[int, np.ndarray]) -> np.ndarray:
        """The goal pair (``kernels.goal_pair``) of padded copies of both goals' grid-shaped
        arrays, ghosts filled."""
        pair = K.goal_pair(np.prod(self.padded_shape))
        for g in GOALS:
            self.interior(pair[g - 1])[...] = interiors[g]
            K.fill_ghosts(pair[g - 1], self.shape, self.ghost)
        return pair

    # -- marching -----------------------------------------------------------------------------
    def run(self, state: MarchState | None = None,
            on_step: Callable[[MarchState], None] | None = None,
            should_stop: Callable[[], bool] | None = None) -> SolveResult:
        """March from ``state`` (default: tau = 0) to t_max.

        ``on_step(state)`` is called after every step with a consistent state (checkpoints,
        progress); the state's arrays are live views, valid until the next step.
        ``should_stop()`` is polled at step boundaries; when true, the run returns early.
        A given ``state`` follows the march's time windows: its ``tw`` is pointed at the live
        arrays (which the returned state holds too).
        """
        # V, the stage outputs and the time windows are goal pairs (kernels.goal_pair)
        if state is None:
            ls, k = self.level_functions()
            V = self.padded_pair({g: np.maximum(ls[g], k) for g in GOALS})
            tw = np.full((2, self.grid.size), np.inf, np.float32)
            for g in GOALS:
                tw[g - 1][(self.interior(V[g - 1]) <= 0).reshape(-1)] = 0.0
            tau, step, snapshots = 0.0, 0, {g: {} for g in GOALS}
        else:
            V = self.padded_pair(state.value)
            tw = np.empty((2, self.grid.size), np.float32)
            for g in GOALS:
                tw[g - 1] = np.asarray(state.tw[g]).reshape(-1)
            tau, step, snapshots = state.tau, state.step, state.snapshots
        n_stages = self.scheme.rk_order
        # stage outputs: intermediate stages write scratch pairs, the last one V in place
        # (forward Euler: a scratch pair swapped with V)
        scratch = [K.goal_pair(V.shape[1]) for _ in range(max(1, n_stages - 1))]
        k2 = self.conflict_table()
        rowidx = K.row_index(self.grid.shape)
        radius = K.RADIUS[self.scheme.space_order]
        # change intervals (padded row layout): of V in the previous step, of each intermediate
        # stage's output; the activity of the stage being computed
        ch_v = K.change_intervals(self.grid.shape, radius)
        ch_s = [K.change_intervals(self.grid.shape, radius) for _ in range(n_stages - 1)]
        # one range of about equal estimated work per Numba thread in each stage: the WENO5
        # kernels balance the rest by claiming work at run time (kernels._claim), and the
        # static split of the other kernels gives a thread the same entries however many
        # ranges it holds
        work = K.Work(self.grid.shape, numba.get_num_threads())
        order = self.scheme.space_order
        snap_set = set(self.sc.solver.snapshots)
        t0 = time.perf_counter()
        updates = 0
        full_steps = 0
        prev_dt = None
        checked = set()
        live = MarchState(tau, step, self._interiors(V),
                          {g: tw[g - 1].reshape(self.grid.shape) for g in GOALS}, snapshots)
        if state is not None:
            state.tw = live.tw  # the given state's time windows follow the march
        for i in range(step, len(self.steps)):
            if should_stop is not None and should_stop():
                break
            tau0 = self.steps[i - 1] if i > 0 else 0.0
            dt = np.float32(self.steps[i] - tau0)
            full = not self.skip or prev_dt is None or dt != prev_dt
            full_steps += full
            prev_dt = dt
            src = V
            for s, w in enumerate(RK_WEIGHTS[n_stages]):
                last = s == n_stages - 1
                if full:
                    n_nodes = work.set_full()
                else:
                    # stage 1 reads V; stage s > 1 reads V pointwise and the previous output
                    # over the stencil
                    cl, chh = ch_v if s == 0 else ch_s[s - 1]
                    K.dilate(cl, chh, ch_v[0], ch_v[1], work.alo, work.ahi, self.shape, radius,
                             radius, K.BEHIND[order])
                    n_nodes = work.schedule()
                if not last:
                    out, changed, mode = scratch[s], ch_s[s], K.INTERMEDIATE
                elif n_stages > 1:
                    out, changed, mode = V, ch_v, K.FINAL_IN_PLACE
                else:
                    out, changed, mode = scratch[0], ch_v, K.FINAL
                changed[0].fill(K.EMPTY_LO)
                changed[1].fill(K.EMPTY_HI)
                # the stage's arrays are checked once (the same arrays return every step)
                key = (s, id(src), id(out))
                K.hji_stage(src, V, out, tw, work, changed[0], changed[1], rowidx, k2, self.coef,
                            self.inv_dx, self.shape, self.ghost, dt, w, tau0, mode, order,
                            self.reference_flux, radius, check=key not in checked)
                checked.add(key)
                updates += n_nodes
                src = out
            if n_stages == 1:
                V, scratch[0] = scratch[0], V
            live.value = self._interiors(V)
            live.tau, live.step = self.steps[i], i + 1
            for h in snap_set:
                if abs(live.tau - h) < 1e-9:
                    for g in GOALS:
                        live.snapshots[g][h] = live.value[g].copy()
            if on_step is not None:
                on_step(live)
        return SolveResult(live, time.perf_counter() - t0, updates, self.dt, full_steps)

    def _interiors(self, V: list[np.ndarray]) -> dict[int, np.ndarray]:
        return {g: self.interior(V[g - 1]) for g in GOALS}


def solve(sc: Scenario, **kwargs) -> SolveResult:
    """Solve a scenario from scratch (library convenience)."""
    return Solver(sc).run(**kwargs)


PREPARE_POINTS = 9  # points per axis of the march that prepares the kernels (the smallest grid)
PREPARE_STEPS = 3.5  # its horizon in steps: full, skipping, skipping, then a shortened full step


def prepare_kernels(sc: Scenario, should_stop: Callable[[], bool] | None = None) -> float:
    """Compile (on first use) or load from Numba's cache every kernel a march of ``sc``'s
    accuracy level calls, so that a solve timed after it times the solve alone; returns the
    seconds it took (s).

    It marches a copy of the scenario on PREPARE_POINTS points per axis over PREPARE_STEPS of
    its steps: a first step that computes every node, steps at the same length that skip (the
    dilation and scheduling kernels) and a shortened last step, through every stage mode of the
    level. The kernels' argument types do not depend on the grid, so the real march then
    compiles nothing (tested). With the cache warm this takes a fraction of a second; a cold
    cache costs the compilation (tens of seconds per level, more for ``very_high``).
    ``should_stop`` is polled between the small march's steps (a kernel being compiled
    finishes first)."""
    t0 = time.perf_counter()
    small = with_overrides(sc, grid__points=PREPARE_POINTS, solver__snapshots=[])
    dt = Solver(small).dt
    Solver(with_overrides(small, solver__t_max=PREPARE_STEPS * dt)).run(should_stop=should_stop)
    return time.perf_counter() - t0
