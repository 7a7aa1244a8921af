"""The learned-state policy's data and training: ``collect-demos``, ``collect-recovery``, ``train-policy``."""

from __future__ import annotations

import time
from pathlib import Path

from bridgelang.cli.common import add, sim_arg, suites_list
from bridgelang.core.case import MAIN_SUITES
from bridgelang.demos.collect import FOLLOW, CollectConfig, Collection, collect
from bridgelang.demos.recovery import RecoveryConfig, collect_recovery
from bridgelang.envs.suites import check_suite
from bridgelang.policies.learned.checkpoint import DEFAULT, WEIGHTS
from bridgelang.policies.learned.features import TEXT_READERS
from bridgelang.policies.learned.train import INSTRUCTIONS, TrainConfig, train

MAIN = ",".join(MAIN_SUITES)


def add_parsers(sub) -> None:
    p = add(sub, "collect-demos", "play the scripted reference policy on freshly sampled scenes into a LeRobot-layout "
                                  "data set (never the evaluation init states)", run_collect_demos)
    p.add_argument("--out", default="data/demos", help="the data set folder (default data/demos)")
    demo_args(p)
    p = add(sub, "collect-recovery", "recovery demonstrations: the learned-state policy plays freshly sampled scenes "
                                     "and the scripted reference policy takes over", run_collect_recovery)
    p.add_argument("--out", default="data/recovery", help="the data set folder (default data/recovery)")
    p.add_argument("--checkpoint", default="", help="the learner (default: the shipped checkpoint)")
    p.add_argument("--replan", type=int, default=6, help="the learner's replan, as evaluated (default 6)")
    p.add_argument("--suites", default=MAIN)
    p.add_argument("--scenes", type=int, default=20, help="sampled scenes per task (default 20)")
    p.add_argument("--demo-seed", type=int, default=0, help="seeds the sampled scenes and the switch steps (default 0)")
    p.add_argument("--while-holding", action="store_true",
                   help="switch at the random step even when the hand holds an object (the expert carries on with it)")
    p.add_argument("--extra-steps", type=int, default=0,
                   help="steps the expert may take past the step limit to finish (default 0)")
    p.add_argument("--workers", type=int, default=2, help="processes, one pinned core each (default 2)")
    sim_arg(p)
    p = add(sub, "train-policy", "train the learned-state policy (collecting its demonstrations first if --data holds "
                                 "none)", run_train_policy)
    p.add_argument("--data", default="data/demos", help="the demonstrations, one folder or several comma-separated "
                                                        "(default data/demos; the first is collected if absent)")
    p.add_argument("--init", help="start from this checkpoint's weights, input statistics and model config "
                                  "(a DAgger round's fine-tune)")
    p.add_argument("--lr", type=float, default=3e-4, help="peak learning rate (default 3e-4)")
    p.add_argument("--out", help="checkpoint folder (default: the one the policy loads, "
                                 "bridgelang/policies/learned/checkpoint)")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--chunk", type=int, default=8, help="actions predicted per step (default 8)")
    p.add_argument("--d-model", type=int, default=128, help="transformer width (default 128; feed-forward 2x)")
    p.add_argument("--layers", type=int, default=3, help="transformer layers (default 3)")
    p.add_argument("--prev-action", action="store_true", help="give the model the action sent last step")
    p.add_argument("--text-reader", default="pooled", choices=TEXT_READERS,
                   help="pooled: one sentence vector (the shipped checkpoints); tokens: the encoder's token states "
                        "read by attention (the token-reader control)")
    p.add_argument("--instructions", default="bare", choices=INSTRUCTIONS,
                   help="bare: each demonstration's task sentence; paraphrase-plan: the positive control's "
                        "(its LIBERO-PRO paraphrase, the scene planner's plan appended on half); subgoal-segments: "
                        "each frame its clause in progress, as a sequenced delivery words it (needs demonstrations "
                        "collected with --follow plan, the default when this collects them)")
    p.add_argument("--seed", type=int, default=0, help="initialisation, split and batch order (default 0)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: more spin on small batches)")
    demo_args(p)


def demo_args(p) -> None:
    p.add_argument("--suites", default=MAIN)
    p.add_argument("--scenes", type=int, default=20, help="sampled scenes played per task (default 20)")
    p.add_argument("--demo-seed", type=int, default=0, help="seeds the sampled scenes and the noise (default 0)")
    p.add_argument("--noise", type=float, default=0.1, help="std of the DART noise on the motion deltas (default 0.1)")
    p.add_argument("--noisy-fraction", type=float, default=0.5, help="share of the scenes played with noise (0.5)")
    p.add_argument("--workers", type=int, default=2, help="processes, one pinned core each (default 2)")
    p.add_argument("--follow", choices=FOLLOW, default=None,
                   help="what the expert is told: task (the bare task sentence; the default) or plan (the scene "
                        "planner's plan, played clause by clause, each frame labelled with its clause)")
    sim_arg(p)


def follow_of(args) -> str:
    if args.follow is not None:
        return args.follow
    return "plan" if getattr(args, "instructions", "bare") == "subgoal-segments" else "task"


def collect_demos(args, out: Path) -> Collection:
    suites = [check_suite(s) for s in suites_list(args.suites)]
    cfg = CollectConfig(scenes=args.scenes, seed=args.demo_seed, noise=args.noise, noisy_fraction=args.noisy_fraction,
                        sim=args.sim, follow=follow_of(args))
    told = "the plan, clause by clause" if cfg.follow == "plan" else "the task sentence"
    print(f"collecting demonstrations: {len(suites)} suites x {cfg.scenes} sampled scenes a task, the scripted reference "
          f"policy told {told}, DART noise {cfg.noise} on {cfg.noisy_fraction:.0%} of the scenes, {args.workers} workers -> {out}",
          flush=True)

    def progress(suite, task_id, c):
        print(f"  {suite}-t{task_id:02d}: kept {c.kept}/{c.played} (failed {c.failed}, refused {c.refused}, "
              f"errors {c.errors}; noisy kept {c.kept_noisy}/{c.played_noisy}"
              + (f"; no clause-by-clause plan {c.no_plan}" if c.no_plan else "") + f"), {c.frames} frames, "
              f"{c.seconds:.0f} s" + (f"; first error: {c.first_error}" if c.first_error else ""), flush=True)

    summary = collect(out, suites, cfg, workers=args.workers, progress=progress)
    t = summary.totals
    print(f"demonstrations: kept {t.kept}/{t.played} episodes ({t.frames} frames; failed {t.failed}, "
          f"refused {t.refused}, errors {t.errors}; with noise kept {t.kept_noisy}/{t.played_noisy}) "
          f"in {summary.seconds:.0f} s", flush=True)
    return summary


def run_collect_demos(args) -> int:
    collect_demos(args, Path(args.out))
    return 0


def run_collect_recovery(args) -> int:
    suites = [check_suite(s) for s in suites_list(args.suites)]
    cfg = RecoveryConfig(checkpoint=args.checkpoint, scenes=args.scenes, seed=args.demo_seed, replan=args.replan,
                         while_holding=args.while_holding, extra_steps=args.extra_steps, sim=args.sim)
    print(f"recovery demonstrations: {len(suites)} suites x {cfg.scenes} sampled scenes a task; the learned-state "
          f"policy ({cfg.checkpoint or 'the shipped checkpoint'}) plays, the scripted reference policy takes over "
          f"and is recorded; {args.workers} workers -> {args.out}", flush=True)

    def progress(suite, task_id, c):
        print(f"  {suite}-t{task_id:02d}: kept {c.kept}/{c.played} (switched at a missed grasp "
              f"{c.switched_missed_grasp}, at random {c.switched_random}, holding {c.switched_holding}; no switch: learner succeeded "
              f"{c.learner_succeeded}, let go {c.learner_let_go}, none {c.no_switch}; expert failed "
              f"{c.failed}, refused {c.refused}, errors {c.errors}), {c.frames} frames, {c.seconds:.0f} s"
              + (f"; first error: {c.first_error}" if c.first_error else ""), flush=True)

    summary = collect_recovery(Path(args.out), suites, cfg, workers=args.workers, progress=progress)
    t = summary.totals
    print(f"recovery: kept {t.kept}/{t.played} scenes ({t.frames} frames; switched {t.switched_missed_grasp} "
          f"at a missed grasp, {t.switched_random} at random, {t.switched_holding} holding; learner succeeded first {t.learner_succeeded}, "
          f"let go first {t.learner_let_go}) in {summary.seconds:.0f} s", flush=True)
    return 0


def run_train_policy(args) -> int:
    from bridgelang.policies.learned.model import ModelConfig  # torch: only when training

    roots, out = [Path(d) for d in suites_list(args.data)], Path(args.out) if args.out else DEFAULT
    data = roots[0]
    for extra in roots[1:]:
        if not (extra / "meta" / "info.json").exists():
            raise ValueError(f"train-policy: {extra} holds no data set (meta/info.json); only the first --data folder "
                             "is collected when absent")
    collect_s = None
    if not (data / "meta" / "info.json").exists():
        t0 = time.perf_counter()
        collect_demos(args, data)
        collect_s = time.perf_counter() - t0
    else:
        print(f"using the demonstrations in {', '.join(map(str, roots))} (remove {data} to collect it again)")
    meta = train(roots if len(roots) > 1 else data, out,
                 ModelConfig(chunk=args.chunk, d_model=args.d_model, layers=args.layers, ff=2 * args.d_model,
                             prev_action=args.prev_action, text_reader=args.text_reader),
                 TrainConfig(epochs=args.epochs, seed=args.seed, threads=args.threads, batch=args.batch, lr=args.lr,
                             instructions=args.instructions),
                 init=Path(args.init) if args.init else None)
    size = (out / WEIGHTS).stat().st_size
    print(f"train-policy: data collection {'%.0f s' % collect_s if collect_s is not None else 'skipped (reused)'}, "
          f"training {meta['train_seconds']:.0f} s, checkpoint {out} ({size / 1e6:.2f} MB, {meta['parameters']:,} "
          f"parameters, seed {args.seed})")
    return 0
