"""The report's plots (matplotlib, headless): per-suite success with interval whiskers, the
fix/break matrix of each mode against none, and failure-mode counts."""

from __future__ import annotations

from pathlib import Path

from bridgelang.analysis.failure_modes import FAILURE_MODES, failure_counts
from bridgelang.analysis.pairs import outcomes, pair, success_rate
from bridgelang.analysis.summary import modes_of, suites_of


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # headless: no display on CI or a compute node
    import matplotlib.pyplot as plt

    return plt


def make_plots(records: list[dict], out_dir: Path) -> dict[str, Path]:
    """Write the PNGs into ``out_dir``; returns name -> path for the ones that apply."""
    plt = _pyplot()
    suites, modes = suites_of(records), modes_of(records)
    out = {"suite_rates": _suite_bars(plt, records, suites, modes, out_dir / "suite_rates.png")}
    if "none" in modes and len(modes) > 1:
        out["fix_break"] = _fix_break(plt, records, [m for m in modes if m != "none"], out_dir / "fix_break.png")
    out["failure_modes"] = _failure_bars(plt, records, modes, out_dir / "failure_modes.png")
    return out


def _suite_bars(plt, records, suites, modes, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(suites) * max(1, len(modes)) / 2), 4))
    width = 0.8 / len(modes)
    for i, mode in enumerate(modes):
        xs, ys, err = [], [], [[], []]
        for j, suite in enumerate(suites):
            rs = [r for r in records if r.suite == suite and r.mode == mode]
            if not rs:
                continue
            rate = success_rate(rs)
            lo, hi = rate.interval
            xs.append(j + i * width - 0.4 + width / 2)
            ys.append(100 * rate.value)
            err[0].append(max(0.0, 100 * (rate.value - lo)))  # max: the interval's float edge can sit 1e-16 inside
            err[1].append(max(0.0, 100 * (hi - rate.value)))
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=mode)
    ax.set_xticks(range(len(suites)), suites)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success (%), 95% Wilson whiskers")
    ax.legend(fontsize=8, ncols=min(len(modes), 6), loc="upper center", bbox_to_anchor=(0.5, -0.12))
    ax.set_title("Success by suite and mode")
    return _save(plt, fig, path)


def _fix_break(plt, records, modes, path: Path) -> Path:
    ref = outcomes(records, "none")
    fig, axes = plt.subplots(1, len(modes), figsize=(2.8 * len(modes), 2.9), squeeze=False)
    for ax, mode in zip(axes[0], modes):
        p = pair(ref, outcomes(records, mode))
        grid = [[p.both, p.breaks], [p.fixes, p.neither]]
        ax.imshow(grid, cmap="Blues", vmin=0, vmax=max(1, p.n))
        for (y, x), label in zip([(0, 0), (0, 1), (1, 0), (1, 1)], ["both", "breaks", "fixes", "neither"]):
            dark = grid[y][x] > 0.6 * p.n  # white text on the dark cells
            ax.text(x, y, f"{label}\n{grid[y][x]}", ha="center", va="center", fontsize=9, fontweight="bold",
                    color="white" if dark else ("darkred" if label == "breaks" else "black"))
        ax.set_xticks([0, 1], ["success", "failure"], fontsize=8)
        ax.set_yticks([0, 1], ["success", "failure"], fontsize=8)
        ax.set_xlabel(f"with {mode}", fontsize=8)
        ax.set_ylabel("with none", fontsize=8)
        ax.set_title(f"{mode} vs none (n={p.n})", fontsize=9)
    fig.suptitle("Fixes and breaks on identical cases", fontsize=10)
    return _save(plt, fig, path)


def _failure_bars(plt, records, modes, path: Path) -> Path:
    # wide enough for each arm's name (a sequenced arm's is long), + the legend's column
    width = max(5, 1.2 * len(modes), 0.1 * max(map(len, modes), default=0) * len(modes))
    fig, ax = plt.subplots(figsize=(width + 1.4, 3.5))
    bottom = [0] * len(modes)
    for fm in FAILURE_MODES:
        counts = [failure_counts([r for r in records if r.mode == m]).get(fm, 0) for m in modes]
        ax.bar(modes, counts, bottom=bottom, label=fm)
        bottom = [b + c for b, c in zip(bottom, counts)]
    ax.set_ylabel("failed episodes")
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.set_title("Failure modes by fusion mode")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)  # beside the axes: over no bar
    return _save(plt, fig, path)


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")  # tight: a legend outside the axes stays in the picture
    plt.close(fig)
    return path
