"""The HJI solver against the closed form (convergence) and the invariants of the VI."""

from __future__ import annotations

import numpy as np
import pytest

from brtcli.model.dynamics import Dynamics
from brtcli.model.grid import Grid
from brtcli.model.scenario import with_overrides
from brtcli.model.sets import conflict_box, goal_box, in_box
from brtcli.solver.accuracy import goal_accuracy
from brtcli.solver.march import Solver, schedule

from .conftest import ROOT

GRIDS = (13, 21, 33)


def other_scenario(paper):
    """Different bounds and zone geometry from the paper's."""
    return with_overrides(paper, zone__s1_enter=14.0, zone__s1_exit=19.0, zone__s2_enter=22.0,
                          zone__s2_exit=26.0, limits__v_max=15.0, limits__u_min=-6.0,
                          limits__u_max=2.0, limits__d_min=-0.5, limits__d_max=1.5)


@pytest.fixture(scope="module", params=["paper", "other"])
def convergence(request, paper_scenario):
    base = paper_scenario if request.param == "paper" else other_scenario(paper_scenario)
    base = with_overrides(base, solver__t_max=4.0, solver__snapshots=[3.0])
    rows = []
    for n in GRIDS:
        sc = with_overrides(base, grid__points=n)
        solver = Solver(sc)
        res = solver.run()
        rows.append({g: goal_accuracy(sc, solver.grid, g, res.state.tw[g]) for g in (1, 2)})
    return request.param, rows


@pytest.mark.parametrize("goal", [1, 2])
def test_brt_membership_agreement_rises_with_grid_refinement(convergence, goal):
    _, rows = convergence
    agreement = [r[goal].agreement for r in rows]
    assert all(b > a for a, b in zip(agreement, agreement[1:], strict=False)), agreement
    assert agreement[-1] >= 0.99
    # far from the exact tube boundary, membership is exact
    assert rows[-1][goal].agreement_far >= 0.9999


@pytest.mark.parametrize("goal", [1, 2])
def test_time_window_error_falls_with_grid_refinement(convergence, goal):
    _, rows = convergence
    err = [r[goal].tw_mean_abs_err_far for r in rows]
    assert all(b < a for a, b in zip(err, err[1:], strict=False)), err
    assert err[-1] <= 0.1


def test_high_accuracy_beats_low_accuracy_on_the_same_grid(smoke_scenario):
    acc = {}
    for level in ("low", "high"):
        sc = with_overrides(smoke_scenario, solver__accuracy=level)
        solver = Solver(sc)
        res = solver.run()
        acc[level] = [goal_accuracy(sc, solver.grid, g, res.state.tw[g]) for g in (1, 2)]
    for g in (0, 1):
        assert acc["high"][g].agreement > acc["low"][g].agreement
        assert acc["high"][g].tw_mean_abs_err_far < acc["low"][g].tw_mean_abs_err_far


@pytest.fixture(scope="module")
def snapshots_run(smoke_scenario):
    sc = with_overrides(smoke_scenario, solver__snapshots=[1.0, 2.0, 3.0])
    solver = Solver(sc)
    return sc, solver, solver.run().state


def test_value_never_increases_with_time_to_go(snapshots_run):
    sc, solver, st = snapshots_run
    for g in (1, 2):
        v0 = solver.initial_state().value[g]
        seq = [v0] + [st.snapshots[g][h] for h in (1.0, 2.0, 3.0)] + [st.value[g]]
        for a, b in zip(seq, seq[1:], strict=False):
            assert np.all(b <= a)
        assert np.any(seq[-1] < seq[0])  # the tube does grow


def test_value_respects_the_avoid_constraint(snapshots_run):
    sc, solver, st = snapshots_run
    _, k = solver.level_functions()
    for g in (1, 2):
        assert np.all(st.value[g] >= k)
        assert np.all(st.value[g][k >= 0] >= 0)


def test_time_window_is_zero_in_goal_and_infinite_in_conflict(snapshots_run):
    sc, solver, st = snapshots_run
    S1, _, S2, _ = solver.grid.mesh()
    in_c = in_box(S1, S2, conflict_box(sc))
    for g in (1, 2):
        in_g = in_box(S1, S2, goal_box(sc, g))
        tw = st.tw[g]
        assert np.all(tw[in_g] == 0)
        assert np.all(np.isinf(tw[in_c & ~in_g]))
        finite = np.isfinite(tw)
        assert np.all(tw[finite] <= sc.solver.t_max + 1e-6)
        # a node is in the tube at t_max exactly when its window is finite
        assert np.array_equal(finite, st.value[g] <= 0)


def test_schedule_lands_on_every_horizon_with_steps_no_longer_than_dt():
    ends = schedule(4.0, (1.0, 2.5), 0.3)
    assert ends[-1] == 4.0 and 1.0 in ends and 2.5 in ends
    steps = np.diff([0.0, *ends])
    assert np.all(steps <= 0.3 + 1e-12) and np.all(steps > 0)


def test_time_step_satisfies_the_cfl_condition(smoke_scenario):
    dyn = Dynamics.from_scenario(smoke_scenario)
    grid = Grid.from_scenario(smoke_scenario)
    dt = dyn.stable_step(grid, smoke_scenario.solver.cfl)
    rates = np.array([20.0, 8.0, 20.0, 1.0])  # v_max, |u_min|, v_max, |d|: by hand
    assert dt * np.sum(rates / grid.spacing) == pytest.approx(smoke_scenario.solver.cfl)


@pytest.mark.parametrize("ghost", [2, 3])
def test_ghost_layers_extend_a_linear_field_exactly(ghost):
    from brtcli.solver.kernels import fill_ghosts

    shape = np.array([9, 10, 11, 12], dtype=np.int64)
    pshape = tuple(int(n) + 2 * ghost for n in shape)
    idx = np.meshgrid(*(np.arange(n) - float(ghost) for n in pshape), indexing="ij")
    linear = (1.0 + 0.5 * idx[0] - 0.25 * idx[1] + 2.0 * idx[2] - idx[3]).astype(np.float32)
    inner = (slice(ghost, -ghost),) * 4
    flat = np.zeros(linear.size, np.float32)
    flat.reshape(pshape)[inner] = linear[inner]
    fill_ghosts(flat, shape, ghost)
    got = flat.reshape(pshape)
    for ax in range(4):  # face ghosts: all other axes interior
        sl = list(inner)
        for layer in [*range(ghost), *range(pshape[ax] - ghost, pshape[ax])]:
            sl[ax] = layer
            np.testing.assert_allclose(got[tuple(sl)], linear[tuple(sl)], atol=1e-5)


@pytest.mark.parametrize("ghost", [1, 2, 3, 4])
def test_face_ghost_refill_equals_the_full_fill_at_any_depth(ghost):
    """fill_face_ghosts over every node of every row writes the axis-0, 1, 2 face ghosts of
    fill_ghosts, bit for bit, at any depth (its row loop writes the first three layers in one
    pass and deeper ones layer by layer), and nothing else."""
    from brtcli.solver import kernels as K

    shape = np.array([5, 6, 7, 9], dtype=np.int64)
    pshape = tuple(int(n) + 2 * ghost for n in shape)
    size = int(np.prod(pshape))
    inner = (slice(ghost, -ghost),) * 4
    rng = np.random.default_rng(ghost)
    pair = K.goal_pair(size)
    for g in (0, 1):
        pair[g].reshape(pshape)[inner] = rng.normal(size=tuple(shape)).astype(np.float32)
    full = pair.copy()
    for g in (0, 1):
        K.fill_ghosts(full[g], shape, ghost)
        # fill_ghosts also fills the last axis's ghosts, which the stage refills in the row
        last = full[g].reshape(pshape)
        last[..., :ghost] = 0.0
        last[..., -ghost:] = 0.0
    work = K.Work(tuple(shape), 2)
    work.set_full()
    clo, chi = K.change_intervals(tuple(shape))
    K.fill_face_ghosts(pair.reshape(-1), work.alo, work.ahi, clo, chi, shape, ghost, K.MAX_PAD,
                       False)
    np.testing.assert_array_equal(pair, full)
    assert np.count_nonzero(pair) > np.count_nonzero(pair.reshape(2, *pshape)[(slice(None),
                                                                               *inner)])


def _march_arrays(sc, **kwargs):
    solver = Solver(sc, **kwargs)
    res = solver.run()
    st = res.state
    arrays = {}
    for g in (1, 2):
        arrays[f"value{g}"] = st.value[g].copy()
        arrays[f"tw{g}"] = st.tw[g].copy()
        for h, snap in st.snapshots[g].items():
            arrays[f"snap{g}_{h}"] = snap
    return solver, res, arrays


@pytest.mark.parametrize("level, points", [("low", 17), ("high", 17), ("very_high", 13)])
def test_skipping_unchanged_segments_gives_identical_arrays(smoke_scenario, level, points):
    """Work skipping is exact: every stored array equals the one computed at every node, with
    snapshot horizons that shorten steps (each shortened step and the one after compute all)."""
    sc = with_overrides(smoke_scenario, solver__accuracy=level, grid__points=[points, 14, 15, 16],
                        solver__snapshots=[1.05, 2.5])
    solver, res, skip = _march_arrays(sc)
    _, res_full, full = _march_arrays(sc, skip=False)
    for key in full:
        assert np.array_equal(skip[key], full[key]), key
    everything = 2 * solver.grid.size * solver.scheme.rk_order * len(solver.steps)
    assert res_full.point_updates == everything
    assert res.point_updates < everything  # and it did skip work
    dts = np.diff([0.0, *solver.steps]).astype(np.float32)
    changes = int(np.sum(dts[1:] != dts[:-1]))
    assert 1 <= res.full_steps <= 1 + changes


def test_skipping_after_resume_gives_identical_arrays(smoke_scenario):
    """A run continued from a mid-way state (a checkpoint) equals the uninterrupted run."""
    sc = with_overrides(smoke_scenario, grid__points=15)
    _, _, whole = _march_arrays(sc)
    solver = Solver(sc)
    calls = []

    def stop_after_40_steps():
        calls.append(1)
        return len(calls) > 40

    part = solver.run(should_stop=stop_after_40_steps)
    st = part.state
    saved = type(st)(st.tau, st.step, {g: st.value[g].copy() for g in (1, 2)},
                     {g: st.tw[g].copy() for g in (1, 2)}, {g: dict(st.snapshots[g]) for g in (1, 2)})
    assert 0 < saved.step < len(solver.steps)
    rest = Solver(sc).run(saved).state
    for g in (1, 2):
        assert np.array_equal(rest.value[g], whole[f"value{g}"])
        assert np.array_equal(rest.tw[g], whole[f"tw{g}"])


def _random_godunov_cases(rng, n=4000):
    pm = rng.normal(size=n) * rng.choice([1e-3, 1.0, 50.0], size=n)
    pp = rng.normal(size=n) * rng.choice([1e-3, 1.0, 50.0], size=n)
    pm[::7] = 0.0
    pp[::11] = pm[::11]
    lo = rng.uniform(-8, 3, size=n)
    hi = lo + rng.uniform(0, 6, size=n)
    hi[::5] = lo[::5]  # a collapsed (saturated) range
    return pm, pp, lo, hi


def test_upwind_flux_equals_the_exact_godunov_flux():
    """The speed-axis fluxes in upwind form equal the exact Godunov flux (max of h over
    [p-, p+], or min over [p+, p-]) for ranges with and without 0, in float64."""
    from brtcli.model.dynamics import godunov_term, upwind_max, upwind_min

    rng = np.random.default_rng(7)
    for pm, pp, lo, hi in zip(*_random_godunov_cases(rng), strict=True):
        parts = (max(lo, 0.0), min(lo, 0.0), max(hi, 0.0), min(hi, 0.0))
        # control axis: h(p) = min over u in [lo, hi] of u p: c_pos = lo, c_neg = hi
        z = 0.0 if lo <= 0.0 <= hi else np.inf
        assert upwind_min(pm, pp, *parts, z) == pytest.approx(godunov_term(pm, pp, hi, lo),
                                                              rel=1e-12, abs=1e-12)
        # disturbance axis: h(p) = max over d in [lo, hi] of d p: c_pos = hi, c_neg = lo
        z = 0.0 if lo <= 0.0 <= hi else -np.inf
        assert upwind_max(pm, pp, *parts, z) == pytest.approx(godunov_term(pm, pp, lo, hi),
                                                              rel=1e-12, abs=1e-12)


# The documented tolerance between the fast and the reference kernels (docs/solver.md): the
# upwind-form flux and the one-division WENO5 weights differ from the textbook forms by float32
# rounding in each step, which ENO2's stencil choice can amplify.
FLUX_TOL = {"membership": 1e-4, "tw_s": 5e-3, "value_m": 0.02}


def test_upwind_flux_solver_matches_the_reference_flux_within_the_documented_tolerance(
        smoke_scenario):
    """The fast kernels against the reference ones (the Godunov flux; with WENO5 also the
    textbook weights ``weno5_reference``)."""
    for level in ("low", "high", "very_high"):
        sc = with_overrides(smoke_scenario, solver__accuracy=level)
        _, _, fast = _march_arrays(sc)
        _, _, ref = _march_arrays(sc, reference_flux=True)
        for g in (1, 2):
            a, b = fast[f"tw{g}"], ref[f"tw{g}"]
            assert np.mean(np.isfinite(a) != np.isfinite(b)) <= FLUX_TOL["membership"]
            both = np.isfinite(a) & np.isfinite(b)
            assert np.max(np.abs(a[both] - b[both])) <= FLUX_TOL["tw_s"]
            assert np.max(np.abs(fast[f"value{g}"] - ref[f"value{g}"])) <= FLUX_TOL["value_m"]


@pytest.mark.parametrize("accuracy", ["low", "high", "very_high"])
def test_stage_ghosts_equal_a_separate_ghost_fill(smoke_scenario, accuracy):
    """After a stage of each mode its scheme runs (forward Euler; intermediate, in place; every
    node, then on random intervals of random rows), the ghost layers it refilled equal a full
    extrapolation of its output."""
    from brtcli.solver import kernels as K

    sc = with_overrides(smoke_scenario, grid__points=[9, 10, 11, 20], solver__accuracy=accuracy)
    solver = Solver(sc)
    ls, k = solver.level_functions()
    A = solver.padded_pair({g: np.maximum(ls[g], k) for g in (1, 2)})
    B = solver.padded_pair({g: np.maximum(ls[g], k) + 0.5 for g in (1, 2)})
    tw = np.full((2, solver.grid.size), np.inf, np.float32)
    n_rows = int(np.prod(solver.grid.shape[:3]))
    common = (K.row_index(solver.grid.shape), solver.conflict_table(), solver.coef,
              solver.inv_dx, solver.shape, solver.ghost, solver.dt)
    rng = np.random.default_rng(3)
    work = K.Work(solver.grid.shape, 5)
    refilled = 0
    for mode in K.STAGE_MODES[solver.scheme.space_order]:
        for random_rows in (False, True):
            if random_rows:
                work.alo[:] = rng.integers(0, 20, 2 * n_rows)
                work.ahi[:] = np.where(rng.random(2 * n_rows) < 0.3,
                                       rng.integers(0, 21, 2 * n_rows), 0)
                assert 0 < work.schedule() < 2 * solver.grid.size
            else:
                assert work.set_full() == 2 * solver.grid.size
            clo, chi = K.change_intervals(solver.grid.shape)
            # in place: out is base (A), read from B; otherwise from A into B
            src, base, out = (B, A, A) if mode == K.FINAL_IN_PLACE else (A, A, B)
            before = out.copy()
            K.hji_stage(src, base, out, tw, work, clo, chi, *common, 0.25, 0.0, mode,
                        solver.scheme.space_order)
            for g in (0, 1):
                separate = out[g].copy()
                K.fill_ghosts(separate, solver.shape, solver.ghost)
                np.testing.assert_array_equal(out[g], separate)
            refilled += int(np.sum(solver.interior(out[0]) != solver.interior(before[0])))
            if mode != K.FINAL_IN_PLACE:
                A, B = B, A  # the next stage starts from this output
    assert refilled > 0


@pytest.mark.parametrize("accuracy", ["low", "high", "very_high"])
def test_stage_writes_no_node_outside_its_active_intervals(smoke_scenario, accuracy):
    """A stage computes whole blocks of H_BLOCK nodes from each interval's start, past its end
    and into the next row's ghosts and first node: of the output's grid nodes and time windows
    it changes only those inside the active intervals (random intervals of random rows, many
    ending at the row's last node, in every mode its scheme runs)."""
    from brtcli.solver import kernels as K

    sc = with_overrides(smoke_scenario, grid__points=[9, 10, 11, 20], solver__accuracy=accuracy)
    solver = Solver(sc)
    ls, k = solver.level_functions()
    A = solver.padded_pair({g: np.maximum(ls[g], k) for g in (1, 2)})
    B = solver.padded_pair({g: np.maximum(ls[g], k) + 0.5 for g in (1, 2)})
    n3 = solver.grid.shape[3]
    n_rows = int(np.prod(solver.grid.shape[:3]))
    common = (K.row_index(solver.grid.shape), solver.conflict_table(), solver.coef,
              solver.inv_dx, solver.shape, solver.ghost, solver.dt)
    rng = np.random.default_rng(5)
    work = K.Work(solver.grid.shape, 3)
    for mode in K.STAGE_MODES[solver.scheme.space_order]:
        lo = rng.integers(0, n3, 2 * n_rows)
        hi = np.where(rng.random(2 * n_rows) < 0.5, n3, rng.integers(0, n3 + 1, 2 * n_rows))
        work.alo[:], work.ahi[:] = lo, np.where(rng.random(2 * n_rows) < 0.4, hi, 0)
        assert work.schedule() > 0
        active = np.zeros((2, n_rows, n3), bool)
        j = np.arange(n3)
        for e in work.entries[:work.n_entries]:
            active[e // n_rows, e % n_rows] = (j >= work.alo[e]) & (j < work.ahi[e])
        # tube values that cross zero in this stage wherever the stage computes
        src, base, out = (B, A, A) if mode == K.FINAL_IN_PLACE else (A, A, B.copy())
        out_before = out.copy()
        tw = rng.uniform(5.0, 6.0, (2, solver.grid.size)).astype(np.float32)
        tw_before = tw.copy()
        K.hji_stage(src, base, out, tw, work, *K.change_intervals(solver.grid.shape), *common,
                    0.25, 0.0, mode, solver.scheme.space_order)
        for g in (0, 1):
            node_changed = (solver.interior(out[g]) != solver.interior(out_before[g]))
            assert not np.any(node_changed.reshape(n_rows, n3) & ~active[g]), mode
            assert not np.any((tw[g] != tw_before[g]).reshape(n_rows, n3) & ~active[g]), mode
        assert np.any(solver.interior(out[0]) != solver.interior(out_before[0]))


def test_prefetch_is_a_hint_that_neither_faults_nor_writes():
    """The stage kernels prefetch lines up to a plane past an array's end (kernels._prefetch):
    prefetches of indices far outside a small array, and before it, neither fault nor change
    it, and a stage's results do not depend on them (the skipping and mode tests above run the
    prefetching kernels against full extrapolations and unskipped marches)."""
    from numba import njit

    from brtcli.solver import kernels as K

    @njit
    def touch(a, idx):
        for i in idx:
            K._prefetch(a, i)
        return a.sum()

    a = np.arange(16, dtype=np.float32)
    far = np.array([0, 15, 16, 10**6, 10**9, 2**40, -1, -10**6, -10**9], np.int64)
    assert touch(a, far) == np.float32(120.0)
    np.testing.assert_array_equal(a, np.arange(16, dtype=np.float32))


def test_stage_refuses_arrays_that_would_break_its_noalias_promise(smoke_scenario):
    """The stage kernels' arguments are declared noalias (kernels.py): hji_stage refuses, before
    any kernel runs, arrays a stage would write through while another argument reads or writes
    the same memory, and arrays that are not goal pairs."""
    from brtcli.solver import kernels as K

    solver = Solver(with_overrides(smoke_scenario, grid__points=9))
    ls, k = solver.level_functions()
    V = solver.padded_pair({g: np.maximum(ls[g], k) for g in (1, 2)})
    W = K.goal_pair(V.shape[1])
    tw = np.full((2, solver.grid.size), np.inf, np.float32)
    work = K.Work(solver.grid.shape, 2)
    work.set_full()
    clo, chi = K.change_intervals(solver.grid.shape)
    tail = (K.row_index(solver.grid.shape), solver.conflict_table(), solver.coef, solver.inv_dx,
            solver.shape, solver.ghost, solver.dt, 0.0, 0.0)

    def stage(src, base, out, tw_, clo_=clo, mode=K.INTERMEDIATE):
        K.hji_stage(src, base, out, tw_, work, clo_, chi, *tail, mode, 2)

    before = W.copy()
    cases = [((V, V, V, tw), "out must not share memory with src"),
             ((V, V, W, W.reshape(-1)[:tw.size].reshape(tw.shape)),
              "out must not share memory with tw"),
             ((V, V, W, tw, work.alo), "clo must not share memory with work.alo"),
             (([V[0], V[1]], V, W, tw), "goal pairs"),
             ((V, V, W[:, : V.shape[1] // 2], tw), "goal pairs")]
    for args, message in cases:
        with pytest.raises(ValueError, match=message):
            stage(*args)
    with pytest.raises(ValueError, match="FINAL_IN_PLACE needs out to be base"):
        stage(W, V, V.copy(), tw, mode=K.FINAL_IN_PLACE)
    # ENO2 runs TVD-RK2 (intermediate, then in place): there is no forward-Euler ENO2 kernel
    with pytest.raises(ValueError, match="no stage kernel for order 2 in mode 2"):
        stage(V, V, W, tw, mode=K.FINAL)
    assert np.array_equal(W, before)  # nothing was written
    stage(V, V, W, tw)  # the same arrays, used as the march uses them, are accepted
    assert not np.array_equal(W, before)


def test_work_chunks_cover_the_active_entries_in_order_with_balanced_work():
    """schedule_entries lists exactly the non-empty intervals, in order, and cuts them into
    contiguous chunks whose work differs by at most one entry's."""
    from brtcli.solver import kernels as K

    shape = (6, 7, 8, 30)
    rng = np.random.default_rng(5)
    work = K.Work(shape, 4)
    n = work.alo.size
    work.alo[:] = rng.integers(0, 30, n)
    work.ahi[:] = np.where(rng.random(n) < 0.5, rng.integers(0, 31, n), 0)
    nodes = work.schedule()
    active = np.flatnonzero(work.ahi > work.alo)
    assert np.array_equal(work.entries[:work.n_entries], active)
    assert nodes == int(np.sum((work.ahi - work.alo)[active]))
    cost = (work.ahi - work.alo)[active] + K.ENTRY_COST
    per_chunk = [cost[a:b].sum() for a, b in zip(work.starts[:-1], work.starts[1:], strict=True)]
    assert work.starts[0] == 0 and work.starts[-1] == active.size
    assert max(per_chunk) - min(per_chunk) <= 2 * (30 + K.ENTRY_COST)


def test_claims_hand_out_every_entry_of_every_range_once():
    """kernels._claim, used as the WENO5 stage kernels use it (each thread takes its own range
    from the front, then the others' from the back): with the ranges far out of balance, every
    entry is handed out exactly once on the threads there are. On one thread, where the order
    is fixed, the thread of the first range takes it in pieces of OWN_PIECE from the front,
    then all of the second range from its back, each piece a quarter of what is left (at least
    STEAL_PIECE entries), and the second range's own turn finds nothing left."""
    import numba
    from numba import njit, prange

    from brtcli.solver import kernels as K

    @njit(parallel=True)
    def take(claims, n_ranges, taker, count, log, n_log):
        for c in prange(n_ranges):
            for k in range(n_ranges):
                r = c + k if c + k < n_ranges else c + k - n_ranges
                while True:
                    piece = K._claim(claims, r, k == 0)
                    i = piece & K._LOW32
                    j = piece >> 32
                    if i >= j:
                        break
                    for e in range(i, j):
                        count[e] += 1
                        taker[e] = c
                    p = n_log[0]  # the log is only read from a one-thread run
                    if p < log.shape[0]:
                        log[p, 0], log[p, 1], log[p, 2] = c, i, j
                        n_log[0] = p + 1

    def run(starts):
        starts = np.array(starts, np.int64)
        claims = K.claim_words(starts)
        count = np.zeros(starts[-1], np.int64)
        taker = np.full(starts[-1], -1, np.int64)
        log, n_log = np.zeros((20_000, 3), np.int64), np.zeros(1, np.int64)
        take(claims, starts.size - 1, taker, count, log, n_log)
        assert np.all(count == 1), starts
        assert np.all((claims & K._LOW32) >= claims >> 32)  # every range used up
        return taker, log[:n_log[0]]

    for starts in ([0, 200_000, 200_000], [0, 3, 150_001], [0, 7, 7, 90_000, 90_005],
                   [0, 0], [0, 1]):
        run(starts)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        taker, log = run([0, 100, 100_000])
    finally:
        numba.set_num_threads(threads)
    assert np.all(taker == 0)
    own = [(0, 32), (32, 64), (64, 96), (96, 100)]
    assert [tuple(x) for x in log[:4, 1:]] == own and np.all(log[:, 0] == 0)
    front, back = 100, 100_000
    for _, i, j in log[4:]:
        assert (i, j) == (max(back - max(K.STEAL_PIECE, (back - front) // 4), front), back)
        back = i
    assert back == front and len(log) > 10


def test_weno5_stage_results_do_not_depend_on_the_split_of_its_work(smoke_scenario):
    """A WENO5 stage gives the same bits however its entries are split into ranges (balanced,
    all in the first or the last range, many ranges), in both modes its scheme runs: which
    thread claims an entry changes nothing, and no entry is computed twice or left out (a
    second in-place update, or a missed one, would change the values and change intervals)."""
    from brtcli.solver import kernels as K

    sc = with_overrides(smoke_scenario, grid__points=[9, 10, 11, 20], solver__accuracy="very_high")
    solver = Solver(sc)
    ls, k = solver.level_functions()
    n_rows = int(np.prod(solver.grid.shape[:3]))
    common = (K.row_index(solver.grid.shape), solver.conflict_table(), solver.coef,
              solver.inv_dx, solver.shape, solver.ghost, solver.dt)
    rng = np.random.default_rng(11)
    lo = rng.integers(0, 20, 2 * n_rows)
    hi = np.where(rng.random(2 * n_rows) < 0.6, rng.integers(0, 21, 2 * n_rows), 0)
    for mode in K.STAGE_MODES[5]:
        results = []
        for n_ranges, split in ((2, None), (2, "first"), (2, "last"), (7, None)):
            work = K.Work(solver.grid.shape, n_ranges)
            work.alo[:], work.ahi[:] = lo, hi
            assert work.schedule() > 0
            if split is not None:
                work.starts[1:-1] = work.n_entries if split == "first" else 0
            A = solver.padded_pair({g: np.maximum(ls[g], k) for g in (1, 2)})
            B = solver.padded_pair({g: np.maximum(ls[g], k) + 0.5 for g in (1, 2)})
            src, base, out = (B, A, A) if mode == K.FINAL_IN_PLACE else (A, A, B)
            tw = np.full((2, solver.grid.size), np.inf, np.float32)
            clo, chi = K.change_intervals(solver.grid.shape)
            K.hji_stage(src, base, out, tw, work, clo, chi, *common, 0.25, 0.0, mode, 5)
            results.append((out, tw, clo, chi))
        assert np.any(results[0][0] != solver.padded_pair(
            {g: np.maximum(ls[g], k) + (0.0 if mode == K.FINAL_IN_PLACE else 0.5)
             for g in (1, 2)}))
        for other in results[1:]:
            for a, b in zip(results[0], other, strict=True):
                np.testing.assert_array_equal(a, b)


def test_dilation_is_the_stencil_of_the_changed_nodes():
    """The active interval of every row covers every node whose cross stencil (radius r along
    the speed axes, from ``behind`` below to r above along the position axes, where the kernel
    takes D+ only) holds a changed node, and is the smallest interval that does."""
    from brtcli.solver import kernels as K

    shape = (7, 6, 8, 40)
    rng = np.random.default_rng(11)
    for radius, behind in ((1, 1), (2, 1), (2, 2), (3, 2), (3, 3)):
        changed = rng.random((2, *shape)) < 0.004
        clo, chi = K.change_intervals(shape, radius)
        p = [n + 2 * radius for n in shape[:3]]
        lo = clo.reshape(2, *p)
        hi = chi.reshape(2, *p)
        inner = (slice(None), *[slice(radius, radius + n) for n in shape[:3]])
        idx = np.arange(shape[3])
        any_ = changed.any(axis=-1)
        lo[inner] = np.where(any_, np.where(changed, idx, 10**9).min(axis=-1), K.EMPTY_LO)
        hi[inner] = np.where(any_, np.where(changed, idx, -1).max(axis=-1) + 1, K.EMPTY_HI)
        work = K.Work(shape, 2)
        K.dilate(clo, chi, clo, chi, work.alo, work.ahi, np.array(shape), radius, radius,
                 behind)
        need = np.zeros_like(changed)  # brute force: the nodes whose stencil reads a change
        for axis in (1, 2, 3, 4):
            for d in range(-behind if axis in (1, 3) else -radius, radius + 1):
                sl_src = [slice(None)] * 5
                sl_dst = [slice(None)] * 5
                n = changed.shape[axis]
                sl_src[axis] = slice(max(d, 0), n + min(d, 0))
                sl_dst[axis] = slice(max(-d, 0), n - max(d, 0))
                need[tuple(sl_dst)] |= changed[tuple(sl_src)]
        alo = work.alo.reshape(2, *shape[:3])
        ahi = work.ahi.reshape(2, *shape[:3])
        covered = (idx >= alo[..., None]) & (idx < ahi[..., None])
        assert not np.any(need & ~covered)
        has = need.any(axis=-1)
        assert np.array_equal(alo[has], np.argmax(need, axis=-1)[has])
        assert np.array_equal(ahi[has], shape[3] - np.argmax(need[..., ::-1], axis=-1)[has])
        assert np.all(ahi[~has] <= alo[~has])


def test_accuracy_levels_are_validated_in_the_scenario(smoke_scenario):
    from brtcli.errors import ScenarioError

    assert Solver(with_overrides(smoke_scenario, solver__accuracy="very_high")).scheme.ghost == 3
    with pytest.raises(ScenarioError, match="solver.accuracy"):
        with_overrides(smoke_scenario, solver__accuracy="ultra")


@pytest.fixture(scope="module")
def weno_convergence(paper_scenario):
    base = with_overrides(paper_scenario, solver__t_max=3.0, solver__snapshots=[],
                          solver__accuracy="very_high")
    rows = []
    for n in (13, 17, 21):
        sc = with_overrides(base, grid__points=n)
        solver = Solver(sc)
        res = solver.run()
        rows.append({g: goal_accuracy(sc, solver.grid, g, res.state.tw[g]) for g in (1, 2)})
    return rows


@pytest.mark.parametrize("goal", [1, 2])
def test_weno5_converges_to_the_closed_form(weno_convergence, goal):
    """WENO5 + TVD-RK3 against the closed form on 13^4, 17^4, 21^4: both finer grids agree
    better than the coarsest, the finest has the smaller time-window error, and far from the
    exact tube boundary membership is exact. (Far from the boundary the time-window error is
    already at the time-stepping floor, about 5e-4 s, so it is not monotone grid by grid.)"""
    rows = [r[goal] for r in weno_convergence]
    assert all(r.agreement > rows[0].agreement for r in rows[1:]), [r.agreement for r in rows]
    assert rows[-1].agreement >= 0.998
    assert all(r.agreement_far >= 0.9999 for r in rows)
    assert rows[-1].tw_mean_abs_err_far < rows[0].tw_mean_abs_err_far
    assert rows[-1].tw_mean_abs_err_far <= 1e-3


def test_weno5_time_windows_beat_eno2_on_the_same_grid(paper_scenario):
    err = {}
    for level in ("high", "very_high"):
        sc = with_overrides(paper_scenario, grid__points=17, solver__t_max=3.0,
                            solver__snapshots=[], solver__accuracy=level)
        solver = Solver(sc)
        res = solver.run()
        err[level] = [goal_accuracy(sc, solver.grid, g, res.state.tw[g]).tw_mean_abs_err_far
                      for g in (1, 2)]
    for g in (0, 1):
        assert err["very_high"][g] < err["high"][g]


# The documented tolerance of the fast WENO5 (Jiang-Peng form, one division) against the textbook
# form (docs/solver.md): |fast - exact| <= WENO_TOL * max_k |d_k| (both are convex combinations of
# the candidates, |phi_k| <= 10/3 max |d_k|; about 16 float32 epsilons, measured: 6e-7).
WENO_TOL = 2e-6


def _weno_cases(rng):
    """Random and adversarial first differences (float32, rows of five): random over six
    decades, linear data (every S_k = 0, only epsilon), quadratic data (equal S_k), zeros, one
    jump, one large difference among tiny ones, all up to the documented range |d| <= 1e3."""
    cases = [rng.normal(size=(4000, 5)) * scale for scale in (1e-4, 1e-2, 1.0, 30.0, 1e3)]
    lin = rng.normal(size=(500, 1)) * rng.choice([1e-3, 1.0, 1e3], size=(500, 1))
    cases.append(np.repeat(lin, 5, axis=1))
    quad = (np.arange(1, 6)[None, :] * rng.choice([1e-3, 1.0, 1e2], size=(500, 1))
            + rng.normal(size=(500, 1)))
    cases.append(quad)
    cases.append(np.zeros((4, 5)))
    jump = np.zeros((1000, 5))
    jump[np.arange(1000), np.arange(1000) % 5] = rng.choice([-1e3, -1.0, 1.0, 1e3], 1000)
    cases.append(jump)
    mix = rng.normal(size=(1000, 5)) * 1e-4
    mix[np.arange(1000), np.arange(1000) % 5] = rng.choice([-1e3, 1e3], 1000)
    cases.append(mix)
    return np.concatenate(cases).astype(np.float32)


def _weno_textbook(d):
    """The textbook WENO5 (Jiang-Shu weights, epsilon 1e-6) of rows of five first differences
    (float64)."""
    d1, d2, d3, d4, d5 = d.T
    phi = (d1 / 3 - 7 * d2 / 6 + 11 * d3 / 6, -d2 / 6 + 5 * d3 / 6 + d4 / 3,
           d3 / 3 + 5 * d4 / 6 - d5 / 6)
    s = (13 / 12 * (d1 - 2 * d2 + d3) ** 2 + (d1 - 4 * d2 + 3 * d3) ** 2 / 4 + 1e-6,
         13 / 12 * (d2 - 2 * d3 + d4) ** 2 + (d2 - d4) ** 2 / 4 + 1e-6,
         13 / 12 * (d3 - 2 * d4 + d5) ** 2 + (3 * d3 - 4 * d4 + d5) ** 2 / 4 + 1e-6)
    alpha = [c / sk ** 2 for c, sk in zip((0.1, 0.6, 0.3), s, strict=True)]
    return sum(a * p for a, p in zip(alpha, phi, strict=True)) / sum(alpha)


def test_fast_weno5_equals_the_textbook_weights():
    """kernels.weno5_pair and weno5_forward (Jiang-Peng form on raw differences, one division)
    and the reference kernels' weno_minus / weno_plus (textbook form) against a float64
    evaluation of the textbook formula, on values of V built from random and adversarial first
    differences, three spacings and two offsets: within WENO_TOL of it, finite, and exactly 0
    on constant data."""
    from numba import njit

    from brtcli.solver import kernels as K

    @njit(fastmath=K.FASTMATH, error_model="numpy")  # the kernels' flags
    def evaluate(f, inv_dx):
        out = np.empty((f.shape[0], 5), np.float32)
        k13, k3 = K.weno5_factors(inv_dx)
        back = inv_dx / np.float32(6.0)  # the fast forms return 6 dx D
        for i in range(f.shape[0]):
            a = f[i]
            dm, dp = K.weno5_pair(a[0], a[1], a[2], a[3], a[4], a[5], a[6], k13, k3)
            out[i, 0] = dm * back
            out[i, 1] = dp * back
            out[i, 2] = K.weno5_forward(a[1], a[2], a[3], a[4], a[5], a[6], k13, k3) * back
            out[i, 3] = K.weno_minus(a[0], a[1], a[2], a[3], a[4], a[5], inv_dx)
            out[i, 4] = K.weno_plus(a[1], a[2], a[3], a[4], a[5], a[6], inv_dx)
        return out

    rng = np.random.default_rng(12)
    d5 = _weno_cases(rng).astype(np.float64)
    # six differences per row (D- reads the first five, D+ the last five), the sixth repeating
    # the fifth (linear data stays linear) or, in every other row, a random neighbour's
    extra = np.where(np.arange(len(d5)) % 2 == 0, d5[:, 4], rng.permutation(d5[:, 4]))
    d6 = np.column_stack([d5, extra])
    checked = 0
    for dx in (1.0, 0.4, 2.5):
        for offset in (0.0, 37.5):
            f = (offset + np.cumsum(np.column_stack([np.zeros(len(d6)), d6 * dx]), axis=1))
            f = f.astype(np.float32)
            got = evaluate(f, np.float32(1.0 / dx))
            d = np.diff(f.astype(np.float64), axis=1) / dx  # what the float32 values hold
            minus, plus = _weno_textbook(d[:, :5]), _weno_textbook(d[:, :0:-1])
            scale = np.max(np.abs(d), axis=1)
            assert np.all(np.isfinite(got))
            for col, exact in ((0, minus), (1, plus), (2, plus), (3, minus), (4, plus)):
                assert np.all(np.abs(got[:, col] - exact) <= WENO_TOL * scale), (dx, offset, col)
            zero = scale == 0
            assert zero.any() and np.all(got[zero] == 0.0)
            checked += len(f)
    assert checked == 6 * len(d6)


def test_a_run_compiles_only_the_stage_kernels_of_its_scheme():
    """Each (order, mode) stage kernel is compiled on its first call only: a fresh process
    that runs a first-order march (forward Euler: the FINAL mode) has compiled, or loaded from
    the cache, that one kernel and none of the others (what keeps a first `compute` short)."""
    import os
    import subprocess
    import sys

    code = (
        "from brtcli.model.scenario import load_scenario, with_overrides\n"
        "from brtcli.solver import kernels as K\n"
        "from brtcli.solver.march import Solver\n"
        "sc = with_overrides(load_scenario('scenarios/smoke.yaml'), grid__points=9,\n"
        "                    solver__accuracy='low', solver__t_max=0.2, solver__snapshots=[])\n"
        "Solver(sc).run()\n"
        "for (order, mode), k in sorted(K.FAST_STAGES.items()):\n"
        "    print(order, mode, len(k.signatures))\n"
        "for order, k in sorted(K.REF_STAGES.items()):\n"
        "    print('ref', order, len(k.signatures))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True).stdout.split("\n")
    compiled = {tuple(line.split()[:-1]): int(line.split()[-1]) for line in out if line}
    from brtcli.solver import kernels as K

    assert len(compiled) == len(K.FAST_STAGES) + len(K.REF_STAGES)
    assert compiled.pop(("1", str(K.FINAL))) == 1
    assert set(compiled.values()) == {0}


def test_weno5_stage_equals_a_node_by_node_evaluation(smoke_scenario):
    """The WENO5 stage kernels, which compute H in batches of 16-node blocks and 8-node tails
    across rows (kernels._chunk_weno), give every active node bit for bit the value of the
    stage formula evaluated node by node in a plain loop: the same H (``_h_weno``), the same
    update, on random intervals of random rows (lengths 1 to 20, so every block and tail
    combination, in many batches), in both modes the scheme runs. Bit equality holds because
    the kernels' floating-point flags leave every sum in its written order (no 'reassoc')."""
    from numba import njit

    from brtcli.solver import kernels as K

    @njit(fastmath=K.FASTMATH, error_model="numpy")
    def node_by_node(src, base, out, entries, alo, ahi, rowidx, k2, coef, inv_dx, shape, ghost,
                     dt, w_base, in_place):
        u = np.uint64
        st0, st1, st2 = K.strides(shape, ghost)
        ix0, ix1, ix2, ix3 = inv_dx[0], inv_dx[1], inv_dx[2], inv_dx[3]
        wk = (K.weno5_factors(ix0) + K.weno5_factors(ix1) + K.weno5_factors(ix2)
              + K.weno5_factors(ix3))
        sixth = np.float32(1.0 / 6.0)
        for ent in entries:
            i0, i1, i2, row = K._entry_row(ent, rowidx, shape, ghost)
            v1, ulp, ulm, uhp, uhm, uz, cn1, cp1 = K._row_coefficients(coef, i1)
            for j in range(alo[ent], ahi[ent]):
                c = u(row + j)
                h = K._h_weno(src, c, u(j), u(st0), u(2 * st0), u(3 * st0), u(st1),
                              u(2 * st1), u(3 * st1), u(st2), u(2 * st2), u(3 * st2), u(1),
                              u(2), u(3), ix0, ix1 * sixth, ix2 * sixth, ix3 * sixth, wk, coef,
                              v1 * (ix0 * sixth), ulp, ulm, uhp, uhm, uz, cn1, cp1, False)
                old = out[c] if in_place else base[c]
                new = w_base * old + (np.float32(1.0) - w_base) * (
                    src[c] + dt * min(h, np.float32(0.0)))
                out[c] = max(new, k2[i0 * shape[2] + i2])

    sc = with_overrides(smoke_scenario, grid__points=[9, 10, 11, 20], solver__accuracy="very_high")
    solver = Solver(sc)
    ls, k = solver.level_functions()
    A = solver.padded_pair({g: np.maximum(ls[g], k) for g in (1, 2)})
    # a rougher source, so the smoothness weights vary from node to node
    rng = np.random.default_rng(8)
    B = A + rng.uniform(0.0, 0.3, A.shape).astype(np.float32)
    for g in (0, 1):
        K.fill_ghosts(B[g], solver.shape, solver.ghost)
    n3 = solver.grid.shape[3]
    n_rows = int(np.prod(solver.grid.shape[:3]))
    rowidx, k2 = K.row_index(solver.grid.shape), solver.conflict_table()
    work = K.Work(solver.grid.shape, 3)
    for mode in K.STAGE_MODES[5]:
        lo = rng.integers(0, n3, 2 * n_rows)
        work.alo[:] = lo
        work.ahi[:] = np.where(rng.random(2 * n_rows) < 0.6,
                               np.minimum(lo + rng.integers(1, n3 + 1, 2 * n_rows), n3), 0)
        work.schedule()
        lengths = (work.ahi - work.alo)[work.entries[:work.n_entries]]
        assert set(range(1, n3 + 1)) <= set(lengths.tolist())
        in_place = mode == K.FINAL_IN_PLACE
        out = A.copy() if in_place else rng.uniform(-1, 1, A.shape).astype(np.float32)
        expected = out.copy()
        tw = np.full((2, solver.grid.size), np.inf, np.float32)
        K.hji_stage(B, out if in_place else A, out, tw, work,
                    *K.change_intervals(solver.grid.shape), rowidx, k2, solver.coef,
                    solver.inv_dx, solver.shape, solver.ghost, solver.dt, 0.25, 0.0, mode, 5)
        node_by_node(B.reshape(-1), A.reshape(-1), expected.reshape(-1),
                     work.entries[:work.n_entries], work.alo, work.ahi, rowidx, k2, solver.coef,
                     solver.inv_dx, solver.shape, solver.ghost, np.float32(solver.dt),
                     np.float32(0.25), in_place)
        for g in (0, 1):
            np.testing.assert_array_equal(solver.interior(out[g]),
                                          solver.interior(expected[g]))
