"""The sequential paired test: ``power`` (pairs needed, fixed and sequential) and ``sequential summary``.

``compare A B --sequential`` lives with ``compare`` (cli.runs); the argument checks are here so
both share them. Bad input ends in one line naming the bad value (cli.main turns the ValueError
into ``bridgelang: error: ...``).
"""

from __future__ import annotations

from pathlib import Path

from bridgelang.cli.common import add

DISCORDANCES = (0.1, 0.2, 0.3, 0.5)  # the rows of "how discordance changes it"


def sequential_args(p) -> None:
    p.add_argument("--alpha", type=float, default=0.05, help="false-positive rate of 'differs' (default 0.05)")
    p.add_argument("--effect", type=float, default=0.10,
                   help="delta: 'no difference above delta' in success rate, absolute (default 0.10)")


def add_parsers(sub) -> None:
    p = add(sub, "power", "paired episodes needed: the fixed design (exact McNemar) and the sequential test's "
            "expected number, by discordance", run_power)
    p.add_argument("--rate-a", type=float, required=True, help="arm A's success rate, e.g. 0.50")
    p.add_argument("--rate-b", type=float, help="arm B's success rate (or give --effect-size)")
    p.add_argument("--effect-size", type=float, help="p_B - p_A, instead of --rate-b")
    p.add_argument("--discordance", type=float, help="share of pairs that differ (flip rate; default: the "
                   "independent arms' p_A(1-p_B) + p_B(1-p_A))")
    p.add_argument("--alpha", type=float, default=0.05, help="two-sided false-positive rate (default 0.05)")
    p.add_argument("--power", type=float, default=0.80, help="1 - beta (default 0.80)")
    p.add_argument("--sims", type=int, default=2000, help="simulated comparisons per row (default 2000)")
    p.add_argument("--seed", type=int, default=0, help="the simulations' seed (default 0)")
    p = add(sub, "sequential", "the sequential paired test's figures from the committed runs", None)
    ssub = p.add_subparsers(dest="sequential_command", required=True, metavar="ACTION")
    q = add(ssub, "summary", "write baselines/sequential/summary.json (simulated error rates, the committed "
            "comparisons fixed against sequential)", run_summary)
    q.add_argument("--baselines", default="baselines", help="where the committed runs are")
    q.add_argument("--out", default="baselines/sequential/summary.json")
    sequential_args(q)
    q.add_argument("--seed", type=int, default=0, help="the order and simulation seed (default 0)")


def _check_rate(name: str, value: float) -> float:
    if not 0 <= value <= 1:
        raise ValueError(f"{name} must be a rate in [0, 1], got {value!r}")
    return value


def power_rows(args) -> list[str]:
    """The lines ``bridgelang power`` prints (a test reruns the docs' examples through this)."""
    from bridgelang.analysis.sequential import Design
    from bridgelang.analysis.sequential_sim import fixed_pairs, planted, split

    a = _check_rate("--rate-a", args.rate_a)
    if (args.rate_b is None) == (args.effect_size is None):
        raise ValueError("give either --rate-b or --effect-size")
    b = _check_rate("--rate-b", args.rate_b if args.rate_b is not None else a + args.effect_size)
    effect = b - a
    if effect == 0:
        raise ValueError("--rate-b equals --rate-a: there is no effect to power for")
    Design(alpha=args.alpha, effect=abs(effect))  # checks alpha
    if not 0 < args.power < 1:
        raise ValueError(f"--power must be in (0, 1), got {args.power!r}")
    if args.sims < 1:
        raise ValueError(f"--sims must be positive, got {args.sims!r}")
    # the most discordance two rates allow: each arm's successes can all fall on the other's failures
    widest = min(a + b, 2 - a - b)
    given = args.discordance if args.discordance is not None else a * (1 - b) + b * (1 - a)
    if not abs(effect) <= given <= widest:
        raise ValueError(f"--discordance must be between |p_B - p_A| = {abs(effect):g} and {widest:g} "
                         f"for rates {a:g} and {b:g}, got {given:g}")
    lines = [(f"p_A {a:g}, p_B {b:g} (effect {effect:+g}), alpha {args.alpha:g}, power {args.power:g}; "
              f"sequential: {args.sims} simulations, seed {args.seed}, capped at the fixed n")]
    rows = sorted({round(given, 4), *(d for d in DISCORDANCES if abs(effect) <= d <= widest)})
    for d in rows:
        qf, qb = split(effect, d)
        n = fixed_pairs(qf, qb, args.alpha, args.power)
        if n is None:
            lines.append(f"discordance {d:g}: fixed design needs more than 20000 pairs")
            continue
        got = planted(Design(alpha=args.alpha, effect=abs(effect), max_pairs=n), abs(effect), d, args.sims, args.seed)
        lo, hi = got.right_direction.interval
        mark = "  <- given" if d == round(given, 4) else ""
        lines.append(f"discordance {d:g}: fixed {n} pairs; sequential mean {got.mean_pairs:.0f} pairs "
                     f"({100 * (1 - got.mean_pairs / n):.0f}% fewer), power {100 * got.right_direction.value:.1f}% "
                     f"[{100 * lo:.1f}, {100 * hi:.1f}]{mark}")
    return lines


def run_power(args) -> int:
    for line in power_rows(args):
        print(line)
    return 0


def run_summary(args) -> int:
    from bridgelang.analysis.sequential_summary import text, write_summary

    doc = write_summary(Path(args.out), Path(args.baselines), alpha=args.alpha, effect=args.effect, seed=args.seed)
    for line in text(doc):
        print(line)
    print(f"wrote {args.out}")
    return 0
