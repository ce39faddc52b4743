"""Figures of a traffic run: the time-space diagram and the delay-vs-demand curves of a sweep."""

from __future__ import annotations

import numpy as np

from brtcli.figures import style
from brtcli.traffic import kernel as K

POLICY_STYLES = {  # colour-blind-safe (Okabe-Ito) colour, marker and line per policy
    "paper": (style.BLUE, "o", "-"),
    "min-delay": (style.BLUISH_GREEN, "s", "--"),
    "fcfs": (style.VERMILLION, "^", "-."),
    "fixed-time": (style.BLACK, "v", ":"),
    "actuated": (style.REDDISH_PURPLE, "D", (0, (5, 1, 1, 1))),
}
SIGNAL_BAR_COLORS = {0: style.VERMILLION, 1: style.BLUISH_GREEN, 2: style.YELLOW}  # red, green, yellow

TRACE_COLUMNS = ("t", "id", "approach", "kind", "s", "v", "signal", "signal_since")
SIGNAL_NAMES = {1: "green", 0: "red", 2: "yellow"}


def trace_rows(trace: list[dict], x) -> list[list]:
    """Rows of TRACE_COLUMNS from the snapshots of ``engine.simulate``: signal of the vehicle's
    approach for the coming step (green, yellow or red) and the time (s) at which the signal
    the approach showed over the last step took its state (the engine's record, drawn by
    ``time_space``)."""
    rows = []
    for snap in trace:
        for i, s, v in zip(snap["ids"], snap["s"], snap["v"], strict=True):
            a = int(x.IV[i, K.I_APPR])
            rows.append([snap["t"], int(i), a + 1, "CAV" if x.IV[i, K.I_KIND] == K.CAV else "CHV",
                         float(s), float(v), SIGNAL_NAMES[int(snap["signal"][a])],
                         float(snap["since"][a])])
    return rows


def signal_intervals(trace: list[dict], approach: int) -> list[tuple[float, float, int]]:
    """(start, end, state) of an approach's signal (1 green, 2 yellow, 0 red) over the trace,
    from the engine's record of signal changes (each snapshot holds the state shown over the
    last step and the step start at which it began), so that a change is drawn at the step it
    happened, not at the next sample. A state that began and ended between two snapshots (less
    than one sample, 0.1 s) is not seen."""
    out: list[list] = []
    for snap in trace:
        st, t0 = int(snap["shown"][approach]), float(snap["since"][approach])
        if st < 0:
            continue
        if not out or t0 != out[-1][0] or st != out[-1][2]:
            if out:
                out[-1][1] = t0
            out.append([t0, snap["t"], st])
        else:
            out[-1][1] = snap["t"]
    return [(a, b, c) for a, b, c in out]


def time_space(trace: list[dict], x, path, title: str = "", dpi: float | None = None) -> None:
    """Time-space diagram: one panel per approach, the rear bumper's travelled distance (m) of
    every vehicle against time (s) (CAV blue, CHV orange), the conflict zone shaded, the
    approach's signal as a bar under the zone (vermillion red, green, yellow). Written in the
    format of the file name's suffix (.png, .pdf, .svg); ``dpi`` for PNG."""
    z = x.sc.zone
    with style.rc():
        fig = style.new_figure((11, 8), dpi)
        axes = fig.subplots(2, 1, sharex=True)
        _time_space_panels(fig, axes, trace, x, z, title)
        style.save(fig, path, dpi)


def _time_space_panels(fig, axes, trace, x, z, title) -> None:
    lo = x.s_spawn
    for a, ax in enumerate(axes):
        tracks: dict[int, list] = {}
        for snap in trace:
            for i, s in zip(snap["ids"], snap["s"], strict=True):
                if x.IV[i, K.I_APPR] == a:
                    tracks.setdefault(int(i), []).append((snap["t"], s))
        for i, pts in tracks.items():
            p = np.array(pts)
            cav = x.IV[i, K.I_KIND] == K.CAV
            ax.plot(p[:, 0], p[:, 1], lw=0.9, color=style.CAV_COLOR if cav else style.CHV_COLOR)
        ax.axhspan(z.s1_enter, z.s1_exit, color="0.85", zorder=0)
        ax.axhline(0.0, color="0.6", lw=0.6, ls=":")
        ax.axhline(x.s_join, color="0.6", lw=0.6, ls="--")
        y0 = z.s1_enter - 6
        for t0, t1, st in signal_intervals(trace, a):
            ax.plot([t0, t1], [y0, y0], color=SIGNAL_BAR_COLORS[st], lw=4, solid_capstyle="butt",
                    gid=f"signal-{a}")
        ax.set_ylim(lo, z.s1_exit + 40)
        ax.set_ylabel(f"approach {a + 1}: s (m, rear bumper)")
        ax.plot([], [], color=style.CAV_COLOR, label="CAV")
        ax.plot([], [], color=style.CHV_COLOR, label="CHV")
        ax.plot([], [], color="0.85", lw=6, label="conflict zone")
        ax.plot([], [], color="0.6", ls="--", lw=0.6, label="join point")
        for code, name in ((1, "green"), (2, "yellow"), (0, "red")):
            ax.plot([], [], color=SIGNAL_BAR_COLORS[code], lw=4, label=f"signal {name}")
        ax.legend(loc="upper left", fontsize=8, ncol=7)
    axes[1].set_xlabel("t (s)")
    fig.suptitle(title or "time-space diagram (bar under the zone: the approach's signal)")


def delay_curves(rows: list[dict], path, metric: str = "mean_delay",
                 dpi: float | None = None) -> None:
    """Delay (s) against demand (veh/h per approach), one panel per CAV share, one curve per
    policy (mean over seeds, bars from the smallest to the largest seed), in the format of the
    file name's suffix."""
    shares = sorted({r["cav_share"] for r in rows})
    with style.rc():
        fig = style.new_figure((3.4 * len(shares), 3.6), dpi)
        axes = fig.subplots(1, len(shares), sharey=True, squeeze=False)
        _delay_panels(axes, rows, shares, metric)
        style.save(fig, path, dpi)


def _delay_panels(axes, rows, shares, metric) -> None:
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    for ax, p in zip(axes[0], shares, strict=True):
        for pol in policies:
            sel = [r for r in rows if r["cav_share"] == p and r["policy"] == pol]
            demands = sorted({r["demand"] for r in sel})
            m, lo, hi = [], [], []
            for d in demands:
                vals = np.array([r[metric] for r in sel if r["demand"] == d and r[metric] is not None])
                m.append(vals.mean() if vals.size else np.nan)
                lo.append(vals.min() if vals.size else np.nan)
                hi.append(vals.max() if vals.size else np.nan)
            m, lo, hi = np.array(m), np.array(lo), np.array(hi)
            color, marker, line = POLICY_STYLES.get(pol, (style.GREY, "o", "-"))
            ax.errorbar(demands, m, yerr=[m - lo, hi - m], marker=marker, ms=3, capsize=2,
                        color=color, ls=line, label=pol)
        ax.set_title(f"CAV share {p * 100:.0f} %")
        ax.set_xlabel("demand per approach (veh/h)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(metric.replace("_", " ") + " (s)")
    axes[0][0].legend(fontsize=8)
