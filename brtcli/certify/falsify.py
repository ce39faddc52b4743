"""Falsification of a store's guarantees by closed-loop simulation (``brtcli verify``).

Starts: N random off-grid starts (each vehicle uniform in [-s_enter, s_enter) m, so before and
inside the control zone, speeds uniform in [0, v_max]; a start whose trigger state would lie
beyond the grid, or whose CHV stands still before the zone, is redrawn), taking Algorithm 1's
decision at the trigger; and nodes of each goal's stored tube (finite Tw_i) with the plan of
that goal, which tests each tube's claim on its own. Every start meets each adversary of
``adversaries.ADVERSARIES``; a **failure** is a trip where the two vehicles are in the conflict
zone at the same time although the decision guarantees safety (decisions 1 and 2, red outside
the dilemma zone, every tube-node trip).

Statistics: the random starts are iid, so with N of them and no failure against an adversary,
the probability that a random start fails against it is below eps = ln(1/beta)/N with
confidence 1 - beta (the zero-failure binomial bound: (1 - eps)^N <= exp(-eps N) = beta).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from brtcli.certify import adversaries as advs
from brtcli.certify import kernel
from brtcli.certify.sim_api import (
    DEFAULT_DT,
    DEFAULT_T_END,
    EPS_S,
    HOLD_MAX,
    HOLD_MIN,
    ControlTables,
    trigger,
)
from brtcli.errors import InputError, SafetyViolation
from brtcli.model.exact import time_to_cover
from brtcli.store.lookup import DEFAULT_RULE as DEFAULT_LOOKUP_RULE
from brtcli.store.lookup import RULES as LOOKUP_RULES

SOURCES = ("random", "tube node, goal 1", "tube node, goal 2")
RULES = ("lookahead", "literal")
ADV_KERNEL = {"worst": kernel.ADV_WORST, "random": kernel.ADV_RANDOM,
              "switch": kernel.ADV_SWITCH, "search": kernel.ADV_SWITCH}


@dataclass(frozen=True)
class VerifySettings:
    """What ``verify`` simulates. ``tube_nodes``: nodes per goal (None: every tube node, 0:
    none); ``rule``: the least-restrictive rule of the sampled controller ('lookahead', the
    default, or 'literal', the paper's eq. 20); ``threshold`` (m) None: the scenario's;
    ``lookup_rule``: the between-node rule of the decision at the trigger (``brtcli.store.lookup``,
    None: its default), the rule a certificate holds for."""

    starts: int = 100_000
    tube_nodes: int | None = 20_000
    adversaries: tuple[str, ...] = advs.ADVERSARIES
    threshold: float | None = None
    rule: str = "lookahead"
    lookup_rule: str | None = None
    dt: float = DEFAULT_DT
    t_end: float = DEFAULT_T_END
    seed: int = 0
    beta: float = 1e-3
    focus_gap: float = 0.05
    chunk: int = 100_000

    def validate(self) -> None:
        if self.starts < 0:
            raise InputError(f"starts: must be >= 0, got {self.starts}")
        if self.tube_nodes is not None and self.tube_nodes < 0:
            raise InputError(f"tube nodes: must be >= 0 or all, got {self.tube_nodes}")
        bad = [a for a in self.adversaries if a not in advs.ADVERSARIES]
        if bad or not self.adversaries:
            raise InputError(f"adversaries: unknown {', '.join(map(repr, bad)) or '(none given)'} "
                             f"(choose from {', '.join(advs.ADVERSARIES)})")
        if self.rule not in RULES:
            raise InputError(f"rule: {self.rule!r} is not one of {', '.join(RULES)}")
        if self.lookup_rule is not None and self.lookup_rule not in LOOKUP_RULES:
            raise InputError(f"lookup rule: {self.lookup_rule!r} is not one of "
                             f"{', '.join(LOOKUP_RULES)}")
        if self.threshold is not None and not (math.isfinite(self.threshold) and self.threshold <= 0):
            raise InputError(f"threshold: must be a number <= 0 (m), got {self.threshold:g}")
        if not (math.isfinite(self.dt) and 0 < self.dt <= 0.5):
            raise InputError(f"dt: must lie in (0, 0.5] s, got {self.dt:g}")
        if not (0 < self.beta < 1):
            raise InputError(f"beta: must lie in (0, 1), got {self.beta:g}")
        if self.seed < 0:
            raise InputError(f"seed: must be >= 0, got {self.seed}")
        if not (math.isfinite(self.focus_gap) and self.focus_gap >= 0):
            raise InputError(f"focus gap: must be a number >= 0 (s), got {self.focus_gap:g}")

    @property
    def lookup(self) -> str:
        """The lookup rule in use (the default of ``brtcli.store.lookup`` when None)."""
        return self.lookup_rule or DEFAULT_LOOKUP_RULE

    def threshold_for(self, sc) -> float:
        return sc.control.threshold if self.threshold is None else float(self.threshold)


@dataclass
class StartSet:
    """Starts advanced to the trigger, with the plan they run and whether it is guaranteed."""

    source: np.ndarray      # (n,) int8 index into SOURCES
    x0: np.ndarray          # (n, 4)
    t_trigger: np.ndarray   # (n,)
    x_trigger: np.ndarray   # (n, 4)
    ev0: np.ndarray         # (n, 4)
    decision: np.ndarray    # (n,) int8, Algorithm 1 at the trigger
    plan: np.ndarray        # (n,) int8: the decision, or the goal of a tube node
    dilemma: np.ndarray     # (n,) bool
    guaranteed: np.ndarray  # (n,) bool

    def __len__(self) -> int:
        return int(self.source.shape[0])

    def take(self, idx) -> StartSet:
        return StartSet(**{k: v[idx] for k, v in asdict(self).items()})


@dataclass
class AdversaryRun:
    """One adversary against every start: gaps (s) and events of each trip."""

    name: str
    events: np.ndarray      # (n, 4) t1_in, t1_out, t2_in, t2_out (nan: did not happen)
    gap: np.ndarray         # (n,) s: time between the occupancies; < 0: both in the zone
    violation: np.ndarray   # (n,) bool
    schedule: np.ndarray    # (n, 5) switching schedule (nan rows: not a switching human)
    seed: np.ndarray        # (n,) int64 random human's seed (-1: not random)
    searched: np.ndarray    # (n,) bool: the switch times were searched for this start
    trips: int = 0
    wall_s: float = 0.0


@dataclass
class Falsification:
    settings: VerifySettings
    starts: StartSet
    runs: dict[str, AdversaryRun]
    wall_s: float
    search_focus: int = 0
    meta: dict = field(default_factory=dict)

    @property
    def trips(self) -> int:
        return sum(r.trips for r in self.runs.values())

    def failures(self) -> list[tuple[str, int]]:
        """(adversary, start index) of every failure (a violation where guaranteed)."""
        out = []
        for name, r in self.runs.items():
            for i in np.flatnonzero(r.violation & self.starts.guaranteed):
                out.append((name, int(i)))
        return out


# ---------------------------------------------------------------------------------------------
# starts

def _advance_np(s, v, a, t, v_max):
    """Position after t (s) at constant a >= 0 with the speed saturating at v_max."""
    if a <= 0:
        return s + v * t
    t_sat = np.maximum((v_max - v) / a, 0.0)
    tt = np.minimum(t, t_sat)
    return s + v * tt + 0.5 * a * tt * tt + v_max * np.maximum(t - t_sat, 0.0)


def random_starts(sc, n: int, rng: np.random.Generator) -> np.ndarray:
    """n random starts (n, 4): s_i uniform in [-s_i_enter, s_i_enter) m, speeds uniform in
    [0, v_max], redrawn where the trigger state would lie beyond the grid (or never come)."""
    z, lim = sc.zone, sc.limits
    out = np.empty((0, 4))
    while out.shape[0] < n:
        m = max(1024, int(1.3 * (n - out.shape[0])))
        x = np.column_stack([rng.uniform(-z.s1_enter, z.s1_enter, m), rng.uniform(0, lim.v_max, m),
                             rng.uniform(-z.s2_enter, z.s2_enter, m), rng.uniform(0, lim.v_max, m)])
        t1 = np.where(x[:, 0] < 0, time_to_cover(-x[:, 0], x[:, 1], lim.u_max, lim.v_max), 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t2 = np.where(x[:, 2] < 0, np.where(x[:, 3] > 0, -x[:, 2] / x[:, 3], np.inf), 0.0)
        tt = np.maximum(t1, t2)
        ok = np.isfinite(tt)
        tt = np.where(ok, tt, 0.0)
        s1t = _advance_np(x[:, 0], x[:, 1], lim.u_max, tt, lim.v_max)
        s2t = x[:, 2] + x[:, 3] * tt
        ok &= (s1t <= z.s_large - 1e-9) & (s2t <= z.s_large - 1e-9)
        out = np.vstack([out, x[ok]])
    return out[:n]


def tube_nodes(tables: ControlTables, goal: int, k: int | None, rng: np.random.Generator) -> np.ndarray:
    """Grid nodes (states (m, 4)) with a finite stored Tw_goal: all (k None) or k at random."""
    flat = np.flatnonzero(np.isfinite(tables.tw[goal - 1]).reshape(-1))
    if k is not None and flat.size > k:
        flat = np.sort(rng.choice(flat, size=k, replace=False))
    idx = np.column_stack(np.unravel_index(flat, tables.shape))
    return tables.lo + idx * tables.h


def build_starts(tables: ControlTables, st: VerifySettings) -> StartSet:
    sc = tables.scenario
    parts = []
    if st.starts:
        x = random_starts(sc, st.starts, np.random.default_rng([st.seed, 0]))
        tr = trigger(tables, x, st.lookup)
        guaranteed = (tr.decision != 3) | ~tr.dilemma
        parts.append((0, tr, tr.decision.copy(), guaranteed))
    if st.tube_nodes != 0:
        rng = np.random.default_rng([st.seed, 1])
        for g in (1, 2):
            x = tube_nodes(tables, g, st.tube_nodes, rng)
            if x.shape[0] == 0:
                continue
            tr = trigger(tables, x, st.lookup)
            parts.append((g, tr, np.full(x.shape[0], g, dtype=np.int8),
                          np.ones(x.shape[0], dtype=bool)))
    if not parts:
        raise InputError("nothing to simulate: no random starts and no tube nodes")
    cat = lambda f: np.concatenate([f(p) for p in parts])  # noqa: E731
    return StartSet(
        source=cat(lambda p: np.full(len(p[2]), p[0], dtype=np.int8)),
        x0=cat(lambda p: p[1].x0), t_trigger=cat(lambda p: p[1].t_trigger),
        x_trigger=cat(lambda p: p[1].x_trigger), ev0=cat(lambda p: p[1].ev0),
        decision=cat(lambda p: p[1].decision), plan=cat(lambda p: p[2]),
        dilemma=cat(lambda p: p[1].dilemma), guaranteed=cat(lambda p: p[3]))


# ---------------------------------------------------------------------------------------------
# trips

def gaps(events: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gap, violation) from event times: gap = later entry - earlier exit (s), +inf if one
    vehicle never entered, negative (or -inf) when both are in the conflict zone at once; the
    violation is the simulator's (a positive-length overlap of the occupancies)."""
    occ = []
    for k in (0, 2):
        entered = ~np.isnan(events[:, k])
        a = np.where(entered, events[:, k], np.inf)
        b = np.where(entered, np.where(np.isnan(events[:, k + 1]), np.inf, events[:, k + 1]), np.inf)
        occ.append((a, b, entered))
    (a1, b1, e1), (a2, b2, e2) = occ
    both = e1 & e2
    with np.errstate(invalid="ignore"):
        gap = np.where(both, np.maximum(a1, a2) - np.minimum(b1, b2), np.inf)
    violation = both & (np.maximum(a1, a2) < np.minimum(b1, b2))
    return gap, violation


class TripRunner:
    """Runs the trip kernel for chosen starts and humans against one set of tables."""

    def __init__(self, tables: ControlTables, starts: StartSet, st: VerifySettings):
        self.tables = tables
        self.starts = starts
        th = st.threshold_for(tables.scenario)
        self.P = kernel.params(tables.scenario, (th, th), st.dt, st.t_end, st.rule == "lookahead",
                               HOLD_MIN, HOLD_MAX, EPS_S)

    def run(self, idx: np.ndarray, adv: str, schedules=None, seeds=None) -> np.ndarray:
        """Event times (k, 4) of the trips of starts idx against adversary adv."""
        s = self.starts
        k = idx.shape[0]
        sch = np.full((k, 5), np.nan) if schedules is None else np.ascontiguousarray(schedules)
        sd = np.zeros(k, dtype=np.int64) if seeds is None else np.ascontiguousarray(seeds, dtype=np.int64)
        out = np.empty((k, kernel.N_OUT))
        t = self.tables
        kernel.trips(np.ascontiguousarray(s.x_trigger[idx]), np.ascontiguousarray(s.t_trigger[idx]),
                     np.ascontiguousarray(s.ev0[idx]), np.ascontiguousarray(s.plan[idx]),
                     ADV_KERNEL[adv], sch, sd, t.value, t.p_v1, t.p_v2, t.lo, t.h, self.P, out)
        return out[:, :4]


def random_seeds(st: VerifySettings, n: int) -> np.ndarray:
    """Per-start seeds of the random human (distinct per verification seed)."""
    return np.int64(st.seed) * np.int64(1_000_000_007) + np.arange(n, dtype=np.int64)


PREPARE_STARTS = 32  # random starts of the falsification that prepares the kernels


def prepare_kernels(tables: ControlTables, st: VerifySettings) -> float:
    """Compile (on first use) or load from Numba's cache the kernels a falsification with
    ``st`` calls, so that a run timed after it (``Falsification.wall_s``, the trips per second)
    times the trips alone; returns the seconds it took (s).

    It falsifies PREPARE_STARTS random starts and a few tube nodes with every adversary of
    ``st``, all of them searched (an unbounded focus gap): every kernel a full run calls, with
    the same argument types, so the run then compiles nothing (tested)."""
    t0 = time.perf_counter()
    falsify(tables, replace(st, starts=PREPARE_STARTS, tube_nodes=2, focus_gap=1e9))
    return time.perf_counter() - t0


def falsify(tables: ControlTables, st: VerifySettings, progress=None) -> Falsification:
    """Run every adversary of ``st`` against every start; ``progress(done, total, what)``."""
    st.validate()
    t0 = time.perf_counter()
    starts = build_starts(tables, st)
    runner = TripRunner(tables, starts, st)
    n = len(starts)
    sc = tables.scenario
    d_min, d_max = sc.limits.d_min, sc.limits.d_max
    runs: dict[str, AdversaryRun] = {}
    plain = [a for a in st.adversaries if a != "search"]
    total = n * len(plain) + (n if "search" in st.adversaries else 0)
    done = 0
    for name in plain:
        t_adv = time.perf_counter()
        sched = advs.random_switching(n, d_min, d_max, np.random.default_rng([st.seed, 2])) \
            if name == "switch" else np.full((n, 5), np.nan)
        seeds = random_seeds(st, n) if name == "random" else np.full(n, -1, dtype=np.int64)
        ev = np.empty((n, 4))
        for a in range(0, n, st.chunk):
            sl = np.arange(a, min(a + st.chunk, n))
            ev[sl] = runner.run(sl, name, sched[sl], np.maximum(seeds[sl], 0))
            done += sl.size
            if progress is not None:
                progress(done, total, name)
        gap, vio = gaps(ev)
        runs[name] = AdversaryRun(name=name, events=ev, gap=gap, violation=vio, schedule=sched,
                                  seed=seeds, searched=np.zeros(n, dtype=bool), trips=n,
                                  wall_s=time.perf_counter() - t_adv)
    focus = 0
    if "search" in st.adversaries:
        t_adv = time.perf_counter()
        smallest = np.full(n, np.inf)
        for r in runs.values():
            smallest = np.minimum(smallest, r.gap)
        near = smallest < st.focus_gap if runs else np.ones(n, dtype=bool)
        sel = np.flatnonzero(starts.guaranteed & (starts.plan != 3) & near)
        focus = int(sel.size)
        sched = np.full((n, 5), np.nan)
        ev = np.full((n, 4), np.nan)
        n_trips = 0
        rng = np.random.default_rng([st.seed, 3])
        block = max(1, st.chunk // 100)
        for a in range(0, sel.size, block):
            part = sel[a:a + block]

            def evaluate(i, s, part=part):
                return gaps(runner.run(part[i], "search", s))[0]

            best, _, k = advs.search(evaluate, part.size, d_min, d_max, rng)
            sched[part] = best
            ev[part] = runner.run(part, "search", best)
            n_trips += k + part.size
            if progress is not None:
                progress(done + int((a + part.size) / max(sel.size, 1) * n), total, "search")
        # the other starts are not searched: their row repeats nothing (no trip, no violation)
        gap, vio = gaps(ev)
        gap[np.setdiff1d(np.arange(n), sel)] = np.inf
        vio[np.setdiff1d(np.arange(n), sel)] = False
        searched = np.zeros(n, dtype=bool)
        searched[sel] = True
        runs["search"] = AdversaryRun(name="search", events=ev, gap=gap, violation=vio,
                                      schedule=sched, seed=np.full(n, -1, dtype=np.int64),
                                      searched=searched, trips=n_trips,
                                      wall_s=time.perf_counter() - t_adv)
        if progress is not None:
            progress(total, total, "search")
    return Falsification(settings=st, starts=starts, runs=runs,
                         wall_s=time.perf_counter() - t0, search_focus=focus)


# ---------------------------------------------------------------------------------------------
# the report

def _category(starts: StartSet) -> np.ndarray:
    """Category name per start."""
    names = np.empty(len(starts), dtype=object)
    rnd = starts.source == 0
    names[rnd & (starts.plan == 1)] = "random start, decision 1"
    names[rnd & (starts.plan == 2)] = "random start, decision 2"
    names[rnd & (starts.plan == 3) & ~starts.dilemma] = "random start, red (outside the dilemma zone)"
    names[rnd & (starts.plan == 3) & starts.dilemma] = "random start, red in the dilemma zone (not guaranteed)"
    names[starts.source == 1] = "tube node, goal 1"
    names[starts.source == 2] = "tube node, goal 2"
    return names


def epsilon_bound(n: int, beta: float) -> float | None:
    """Failure-probability bound ln(1/beta)/n for n iid trials without failure."""
    return math.log(1.0 / beta) / n if n > 0 else None


def summary(f: Falsification, sc) -> dict:
    """JSON-ready summary: trips and failures by adversary and category, the statistics."""
    st = f.settings
    s = f.starts
    cat = _category(s)
    by_adv = {}
    stats = {}
    n_random = int((s.source == 0).sum())
    for name, r in f.runs.items():
        ran = r.searched if name == "search" else np.ones(len(s), dtype=bool)
        fail = r.violation & s.guaranteed & ran
        rows = {}
        for c in dict.fromkeys(cat):
            m = (cat == c) & ran
            if m.any():
                rows[c] = {"starts": int(m.sum()), "failures": int((fail & m).sum()),
                           "violations": int((r.violation & m).sum())}
        by_adv[name] = {"trips": int(r.trips), "starts": int(ran.sum()), "wall_s": round(r.wall_s, 3),
                        "failures": int(fail.sum()), "by_category": rows,
                        "smallest_gap_s": _finite_min(r.gap[s.guaranteed & ran])}
        k = int((fail & (s.source == 0)).sum())
        eps = epsilon_bound(n_random, st.beta) if k == 0 else None
        stats[name] = {"random_starts": n_random, "failures": k, "beta": st.beta,
                       "epsilon": eps, "statement": _statement(name, n_random, k, st.beta)}
    th = st.threshold_for(sc)
    return {
        "settings": {**asdict(st), "adversaries": list(st.adversaries), "threshold": th,
                     "lookup_rule": st.lookup},
        "starts": {SOURCES[k]: int((s.source == k).sum()) for k in range(3)},
        "decisions_random": {str(d): int(((s.source == 0) & (s.decision == d)).sum()) for d in (1, 2, 3)},
        "dilemma_random": int(((s.source == 0) & (s.plan == 3) & s.dilemma).sum()),
        "trips": f.trips,
        "failures": len(f.failures()),
        "adversaries": by_adv,
        "search_focus_starts": f.search_focus,
        "statistics": stats,
        "wall_s": round(f.wall_s, 3),
        "trips_per_s": round(f.trips / max(f.wall_s, 1e-9), 1),
    }


def _finite_min(x):
    x = x[np.isfinite(x)]
    return float(x.min()) if x.size else None


def _statement(name: str, n: int, k: int, beta: float) -> str:
    if n == 0:
        return "no random starts: no statistical statement"
    if k:
        return (f"{k} failure(s) in {n:,} random starts against the {name} human: "
                f"observed failure rate {k / n:.2e}; no guarantee")
    eps = math.log(1 / beta) / n
    return (f"no failure in {n:,} iid random starts against the {name} human: the failure "
            f"probability of a random start is below {eps:.2e} (= ln(1/{beta:g})/{n:,}) "
            f"with confidence {1 - beta:.4g}")


WORST_COLUMNS = ("source", "adversary", "s1", "v1", "s2", "v2", "t_trigger", "s1_trigger",
                 "v1_trigger", "s2_trigger", "v2_trigger", "decision", "plan", "dilemma",
                 "guaranteed", "seed", "a0", "tau1", "a1", "tau2", "a2", "t1_in", "t1_out",
                 "t2_in", "t2_out", "gap_s", "violation")


def worst_rows(f: Falsification, k: int = 50) -> tuple[list[str], list[list]]:
    """The k guaranteed trips with the smallest gaps (failures first), CSV-ready."""
    s = f.starts
    cands = []
    for name, r in f.runs.items():
        ok = s.guaranteed & (np.isfinite(r.gap) | r.violation)
        if name == "search":
            ok &= r.searched
        idx = np.flatnonzero(ok)
        if idx.size > k:
            idx = idx[np.argpartition(r.gap[idx], k)[:k]]
        cands.extend((float(r.gap[i]), name, int(i)) for i in idx)
    cands.sort(key=lambda c: c[0])
    rows = []
    for gap, name, i in cands[:k]:
        r = f.runs[name]
        sch = r.schedule[i]
        rows.append([SOURCES[s.source[i]], name, *map(float, s.x0[i]), float(s.t_trigger[i]),
                     *map(float, s.x_trigger[i]), int(s.decision[i]), int(s.plan[i]),
                     bool(s.dilemma[i]), bool(s.guaranteed[i]),
                     int(r.seed[i]) if r.seed[i] >= 0 else None,
                     *[None if np.isnan(v) else float(v) for v in sch],
                     *[None if np.isnan(v) else float(v) for v in r.events[i]],
                     gap, bool(r.violation[i])])
    return list(WORST_COLUMNS), rows


class VerificationFailed(SafetyViolation):
    """A guarantee was falsified (a failure found), or a repair did not certify (exit code 5, the
    code of every safety gate: ``--fail-on-violation``)."""
