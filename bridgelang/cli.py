"""The ``bridgelang`` command. The bench itself stays plain pytest (``pytest bench``).

Subcommands: ``suites`` and ``tasks`` (the catalog), ``versions``, ``summary RUN``, ``table RUN --out F``, ``plan``
(pre-generate a suite's plans into the cache; resumable), ``serve-planner`` (a planner behind an OpenAI-compatible
route), ``serve-policy NAME`` (a servable policy behind OpenVLA's ``/act`` or openpi's websocket protocol, batched), ``gate RUN`` (the regression gate against the recorded baseline), ``baseline update RUN``, ``report RUN``,
``merge RUN... --out DIR`` (join shards), ``launch`` (run N shards on Slurm or locally and merge them) and
``replay RUN CASE_ID --video F`` (play a recorded case again, checking it is the same episode).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

from bridgelang.envs.protocol import DEFAULT_SIM, SIM_PATHS


def _tasks(args) -> int:
    from bridgelang.envs.suites import check_suite, tasks

    for suite in args.suite or ["libero_spatial", "libero_object", "libero_goal", "libero_10"]:
        for t in tasks(check_suite(suite)):
            print(f"{t.key}\t{t.language}")
    return 0


def _suites(args) -> int:
    from bridgelang.envs.protocol import base_suite
    from bridgelang.envs.suites import available_suites, n_init_states, tasks

    for suite in available_suites():
        perturbs = base_suite(suite)
        print(f"{suite}\t{len(tasks(suite))} tasks\t{n_init_states(suite)} init states\tstep limit of {perturbs}")
    return 0


def _merge(args) -> int:
    from bridgelang.runner.merge import merge_runs

    meta, n = merge_runs([Path(r) for r in args.runs], Path(args.out))
    print(f"merged {len(args.runs)} runs into {args.out}: {n} episodes, config {meta['config_hash']}")
    return 0


def _launch(args) -> int:
    from bridgelang.runner.launch import launch
    from bridgelang.runner.store import new_run_id

    slurm = {k: v for k, v in (("slurm_partition", args.partition), ("cpus_per_task", args.cpus_per_task),
                               ("timeout_min", args.timeout_min)) if v is not None}
    bench_args = [a for a in args.bench_args if a != "--"]
    out = launch(bench_args, shards=args.shards, run_id=args.run_id or new_run_id(), reports_dir=Path(args.reports_dir),
                 executor=args.executor, slurm=slurm)
    print(f"{len(out['shards'])} shards (exit codes {out['shard_exit_codes']}) merged into {out['run_dir']}: "
          f"{out['episodes']} episodes")
    for line in out["failed"]:
        print(f"shard failed: {line}", file=sys.stderr)
    return 1 if out["failed"] or not out["episodes"] else 0


def _replay(args) -> int:
    from bridgelang.runner.replay import replay_case

    done = replay_case(Path(args.run), args.case_id, Path(args.video) if args.video else None)
    print(done.line())
    return 0 if done.same else 1


def _versions(args) -> int:
    from bridgelang.core.record import versions

    print(json.dumps(versions(), indent=2))
    return 0


def _summary(args) -> int:
    from bridgelang.analysis import summary
    from bridgelang.runner.store import read_records

    path = Path(args.run)
    path = path / "episodes.jsonl" if path.is_dir() else path
    if not path.exists():
        print(f"no episode records at {path}", file=sys.stderr)
        return 2
    for line in summary.short_form(read_records(path)):
        print(line)
    return 0


def _gate(args) -> int:
    from bridgelang.analysis.gate import GateSettings, gate_run, save_gate

    settings = GateSettings(alpha=args.alpha, min_effect=args.min_effect, max_error_rate=args.max_error_rate,
                            strict=args.strict)
    result = gate_run(Path(args.run), Path(args.baselines), settings, against=args.against)
    save_gate(result, Path(args.run))
    for line in result.lines():
        print(line)
    return 1 if result.failed else 0


def _compare(args) -> int:
    from bridgelang.analysis.pairs import compare_runs
    from bridgelang.core.config import record_differences
    from bridgelang.runner.store import read_run

    (meta_a, ref), (meta_b, other) = (read_run(Path(r), need_meta=False) for r in (args.reference, args.other))
    config_a, config_b = ((m or {}).get("run_config") or {} for m in (meta_a, meta_b))
    changes = record_differences(config_a, config_b) if config_a and config_b else []
    print(f"{args.other} against {args.reference}" + (f" (config: {'; '.join(changes)})" if changes else ""))
    rows = compare_runs(ref, other)
    if not rows:
        print("no shared cases: the runs played different cases", file=sys.stderr)
        return 2
    for row in rows:
        p = row.paired
        print(f"{row.suite}: {p.n} pairs; reference {p.reference_rate}, other {p.other_rate}; "
              f"flipped {p.fixes + p.breaks} ({p.fixes} to success, {p.breaks} to failure), "
              f"exact McNemar p = {p.p_value:.3f}; identical trajectories {row.same_trajectory}/{p.n}")
    return 0


def _baseline_update(args) -> int:
    from bridgelang.analysis.baselines import update_from_run

    for line in update_from_run(Path(args.run), Path(args.baselines), replace=args.replace):
        print(line)
    print("review the change with `git diff baselines/` before committing it")
    return 0


def _report(args) -> int:
    from bridgelang.analysis.report import write_report

    suites = [x.strip() for x in args.suites.split(",") if x.strip()] if args.suites else None
    md, page = write_report([Path(r) for r in args.runs], Path(args.out) if args.out else None, Path(args.baselines), suites)
    print(f"wrote {md} and {page}")
    return 0


def _table(args) -> int:
    """Write the per-task table of one run, or of several runs that cover different cases (the
    four suites played as two runs), as JSON with config and versions, and markdown."""
    from bridgelang.analysis import summary
    from bridgelang.runner.store import git_commit, read_records

    records, sources = [], []
    for path in args.run:
        run = Path(path)
        rows = read_records(run / "episodes.jsonl")
        if args.modes:
            rows = [r for r in rows if r.mode in args.modes.split(",")]
        meta = json.loads((run / "run.json").read_text()) if (run / "run.json").exists() else {}
        commit = args.commit or meta.get("commit") or f"{git_commit()} (HEAD when tabled; the run did not record one)"
        sources.append({"run": run.name, "commit": commit, "config": meta.get("config"), "episodes": len(rows)})
        records.extend(rows)
    seen = Counter(r.case_id for r in records)
    twice = [k for k, n in seen.items() if n > 1]
    if twice:
        print(f"error: {len(twice)} cases are in more than one run (first: {twice[0]}); a table counts each case once",
              file=sys.stderr)
        return 2
    commits = sorted({s["commit"] for s in sources})
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    body = {"source_run": " + ".join(s["run"] for s in sources), "commit": ", ".join(commits),
            "config": sources[0]["config"] if len(sources) == 1 else None, "sources": sources,
            "versions": records[0].versions if records else {},
            "labels": summary.labels(records) if records else "", "suites": summary.suite_mode_table(records),
            "tasks": summary.per_task_rows(records)}
    out.with_suffix(".json").write_text(json.dumps(body, indent=1) + "\n")
    md = [f"# Per-task results of run {body['source_run']}", "", f"Code: commit `{body['commit']}`. {body['labels']}", "",
          "```", body["suites"], "```", "", summary.per_task_markdown(records), "",
          f"Versions: `{json.dumps(body['versions'])}`", ""]
    out.with_suffix(".md").write_text("\n".join(md))
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')} ({len(records)} episodes)")
    return 0


def _build_planner(args):
    from bridgelang.core.config import key_values
    from bridgelang.planners import PLANNERS

    return PLANNERS.build(PLANNERS.check(args.planner), **key_values(args.planner_option))


def strict_parses(raw: str | None) -> bool:
    """The paper's format consistency: the strict parser accepts the output as written."""
    from bridgelang.text.plan import PlanError, parse_strict

    try:
        parse_strict((raw or "").strip())
    except PlanError:
        return False
    return True


def _frame_path(where: Path, key: str) -> Path:
    import hashlib

    return where / (hashlib.sha256(key.encode()).hexdigest()[:24] + ".npy")


def _kept_frame(where: Path, key: str):
    import numpy as np

    path = _frame_path(where, key)
    return np.load(path) if path.exists() else None


def _keep_frame(where: Path, key: str, image) -> None:
    import numpy as np

    where.mkdir(parents=True, exist_ok=True)
    np.save(_frame_path(where, key), np.asarray(image))


def _plan(args) -> int:
    """Plan every (task, init state) of a suite once into the cache; a rerun only fills gaps. The
    first frames are rendered first, then planned together: a planner with ``plan_many``
    (openai) keeps its ``concurrency`` requests in flight."""
    from tqdm import tqdm

    from bridgelang.core.case import scene_seed
    from bridgelang.envs.protocol import get_protocol
    from bridgelang.envs.suites import check_suite, tasks
    from bridgelang.planners.cache import PlanCache
    from bridgelang.runner.instruct import first_frame
    from bridgelang.runner.rollout import reset_and_settle

    suite = check_suite(args.suite)
    if not 1 <= args.episodes <= 50:
        raise ValueError(f"--episodes must be 1..50, got {args.episodes}")
    cache = PlanCache(_build_planner(args), Path(args.cache))
    protocol, info = get_protocol(args.protocol), cache.info
    from bridgelang.envs.libero_env import LiberoEnv

    items = []
    keep = Path(args.frames) if args.frames and info.needs_image and not info.privileged else None
    with tqdm(total=len(tasks(suite)) * args.episodes, desc=f"first frames {suite}", unit="frame") as bar:
        for task in tasks(suite):
            keys = [f"{suite}|{task.task_id}|{init}|{args.seed}|{protocol.name}|{args.sim}|{protocol.camera_size}"
                    for init in range(args.episodes)]
            kept = [_kept_frame(keep, k) for k in keys] if keep else [None]
            if all(x is not None for x in kept):  # rendered by an earlier run: the same pixels
                items += [(image, task.language, None) for image in kept]
                bar.update(len(kept))
                continue
            with LiberoEnv(task, cameras=info.needs_image, camera_size=protocol.camera_size, sim=args.sim) as env:
                for init, key in zip(range(args.episodes), keys):
                    reset_and_settle(env, init, scene_seed(suite, task.task_id, init, args.seed), protocol)
                    image, scene = first_frame(env, info, task.language)
                    if keep:
                        _keep_frame(keep, key, image)
                    items.append((image, task.language, scene))
                    bar.update(1)
    start = time.perf_counter()
    results = cache.plan_many(items)
    wall = time.perf_counter() - start
    statuses: dict[str, int] = {}
    for result in results:
        statuses[result.status] = statuses.get(result.status, 0) + 1
    in_flight = getattr(cache.planner, "concurrency", 1)
    rate = f"{cache.calls / wall:.2f} plans/s with {in_flight} in flight" if cache.calls else "nothing to plan"
    strict = sum(strict_parses(r.raw) for r in results)
    print(f"{cache.calls} planner calls made in {wall:.1f} s ({rate}), {cache.hits} plans already cached; "
          f"statuses {statuses}; strict-parseable (format-consistent) {strict}/{len(results)} "
          f"({strict / max(1, len(results)):.1%}); cache {args.cache} ({len(cache)} plans)")
    if args.agree_with:
        cases = [(task.task_id, init) for task in tasks(suite) for init in range(args.episodes)]
        same, compared = plan_agreement(results, cases, suite, args.seed, Path(args.agree_with))
        print(f"cleaned subgoals equal to {args.agree_with}'s on the same case (and strict-parseable): "
              f"{same}/{compared}")
    cache.close()
    return 0


def plan_agreement(results, cases, suite: str, seed: int, run_dir: Path) -> tuple[int, int]:
    """How many plans, strict-parseable, clean to the subgoals a reference run's ``cleaned``
    episodes of the same (task, init state, seed) were given; over the cases the run holds."""
    from bridgelang.runner.store import read_records
    from bridgelang.text.clean import clean_plan

    reference = {(r.task_id, r.init_state): r.plan_cleaned for r in read_records(run_dir / "episodes.jsonl")
                 if r.suite == suite and r.mode == "cleaned" and r.seed == seed and r.plan_cleaned is not None}
    if not reference:
        raise ValueError(f"--agree-with {run_dir}: no cleaned episodes of {suite} with seed {seed} and a plan")
    pairs = [(r, reference[c]) for r, c in zip(results, cases) if c in reference]
    same = sum(strict_parses(r.raw) and r.plan is not None and clean_plan(r.plan) == ref for r, ref in pairs)
    return same, len(pairs)


def _dataset(args) -> int:
    """``dataset build``: a source through a teacher into Bridge-CoT records; ``dataset review``:
    the exported verdicts of the review sheet, summarised."""
    from bridgelang.cot.build import BuildConfig, Builder, review_sample

    config = BuildConfig(seed=args.seed, review_fraction=args.review_fraction)
    if args.action == "recheck":
        from bridgelang.cot.build import recheck

        summary = recheck(args.out, config)
        print(f"{summary['episodes']} episodes re-checked: kept {summary['kept']}, dropped {summary['dropped']} "
              f"{summary['reasons']}; moved {summary['moved']}; card {Path(args.out) / 'README.md'}")
        return 0
    if args.action == "review":
        from bridgelang.cot.review import summarise

        if not args.verdicts:
            raise ValueError("dataset review needs --verdicts, the file the review sheet exported")
        ids = [r["id"] for r in review_sample(Path(args.out), config)]
        summary = summarise(ids, args.verdicts)
        (Path(args.out) / "review_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        print(f"review of {summary['sample']} sampled records: {summary['reviewed']} reviewed, {summary['counts']}; "
              f"accepted {summary['accept_rate']}")
        return 0
    from tqdm import tqdm

    from bridgelang.planners.cache import PlanCache

    reader = _cot_reader(args)
    teacher = PlanCache(_build_planner(args), Path(args.cache or Path(args.out) / "teacher_cache.sqlite"))
    with tqdm(desc=f"bridge-cot {reader.name}", unit="episode") as bar:
        summary = Builder(reader, teacher, args.out, config).run(progress=bar)
    print(f"{summary['episodes']} episodes ({summary['resumed_past']} done before this run): kept {summary['kept']}, "
          f"dropped {summary['dropped']} {summary['reasons']}; teacher calls {teacher.calls}, cached {teacher.hits}; "
          f"{summary['build_s']} s; card {Path(args.out) / 'README.md'}")
    return 0


def _cot_reader(args):
    """The ``dataset build`` source named by ``--source``."""
    if args.source == "libero_scenes":
        from bridgelang.cot.readers import LiberoSceneReader

        return LiberoSceneReader([x for x in args.suites.split(",") if x], scenes=args.scenes, seed=args.seed)
    if not args.root:
        raise ValueError(f"--source {args.source} needs --root, the data set's directory")
    if args.source == "bridge_raw":
        from bridgelang.cot.readers import BridgeRawReader

        return BridgeRawReader(args.root, camera=args.camera or "images0")
    if args.source == "rlds":
        from bridgelang.cot.rlds import RldsReader

        image_key = args.image_key or (f"steps/observation/{args.camera}" if args.camera else "")
        return RldsReader(args.root, split=args.split, image_key=image_key, instruction_key=args.instruction_key)
    from bridgelang.cot.lerobot import LeRobotReader

    return LeRobotReader(args.root, camera=args.camera or "")


def _train(args) -> int:
    """Fine-tune the planner on Bridge-CoT records with weighted objects:relations:subgoals loss."""
    from tqdm import tqdm

    from bridgelang.cot.train import TrainConfig, Trainer, parse_weights, training_records

    config = TrainConfig(weights=parse_weights(args.weights), steps=args.steps, lr=args.lr, seed=args.seed,
                         eval_fraction=args.eval_fraction, save_every=args.save_every, lora=args.lora,
                         max_new_tokens=args.max_new_tokens, with_qc_drops=args.with_qc_drops)
    model = args.model
    if model == "tiny":  # no checkpoint to start from: a random-init one, its tokenizer trained on this data
        from bridgelang.cot import tiny

        model = Path(args.out) / "init"
        if not (model / "config.json").exists():
            size = tiny.TinySize(hidden=args.tiny_hidden, layers=args.tiny_layers, vocab=args.tiny_vocab)
            tiny.build(model, tiny.data_corpus(training_records(args.data, args.with_qc_drops)), size, seed=args.seed)
            print(f"built a tiny random-init Qwen2.5-VL (not pretrained) {size} at {model}")
    trainer = Trainer(model, args.data, args.out, config)
    with tqdm(total=config.steps, initial=trainer.step, desc="train", unit="step") as bar:
        summary = trainer.run(progress=bar)
    curve = " ".join(f"{row['loss']:.3f}" for row in trainer.log[:: max(1, len(trainer.log) // 10)])
    print(f"{summary['steps']} steps on {summary['train_records']} records ({summary['records_used']}) in {summary['train_s']} s "
          f"(resumed: {summary['resumed']}); loss {summary['first_loss']} -> {summary['last_loss']} [{curve}]; "
          f"held out: {summary['eval']}; model {Path(args.out) / 'final'} (loads as --planner hf "
          f"--planner-option model_path={Path(args.out) / 'final'})")
    return 0


def _serve_planner(args) -> int:
    from bridgelang.planners import PLANNERS
    from bridgelang.serve.planner import serve

    PLANNERS.check(args.planner)  # a wrong name fails now; the model itself loads while the server answers 503
    print(f"serving planner {args.planner} as model {args.model_name!r} on http://{args.host}:{args.port}/v1 "
          f"(503 until it has loaded)", flush=True)
    serve(lambda: _build_planner(args), args.host, args.port, args.model_name,
          max_body_bytes=args.max_body_mb * 1024 * 1024, max_queue=args.max_queue)
    return 0


def _serve_policy(args) -> int:
    from bridgelang.core.config import key_values
    from bridgelang.policies import POLICIES
    from bridgelang.serve.policy import serve, servable

    options = key_values(args.policy_option, "--policy-option")
    if args.path:
        options["path"] = args.path
    if args.trust_remote_code:
        options["trust_remote_code"] = "true"
    policy = POLICIES.build(args.name, **options)
    servable(policy, args.protocol)  # refuse an unservable policy before loading anything
    health = getattr(policy, "health", None)
    if health is not None:
        health()  # openvla-local loads its checkpoint and runs its self-check here
    route = "/act" if args.protocol == "http" else " (websocket)"
    scheme = "http" if args.protocol == "http" else "ws"
    print(f"serving policy {policy.info.name} ({policy.info.kind}) on {scheme}://{args.host}:{args.port}{route}, "
          f"batches up to {args.max_batch} within {args.max_wait_ms:g} ms", flush=True)
    serve(policy, args.host, args.port, args.protocol, args.max_batch, args.max_wait_ms)
    return 0


def _collect_config(args):
    from bridgelang.demos.collect import CollectConfig

    return CollectConfig(scenes=args.scenes, seed=args.demo_seed, noise=args.noise, noisy_fraction=args.noisy_fraction,
                         sim=args.sim)


def _collect(args, out: Path) -> dict:
    from bridgelang.demos.collect import collect
    from bridgelang.envs.suites import check_suite

    suites = [check_suite(s) for s in args.suites.split(",")]
    cfg = _collect_config(args)
    print(f"collecting demonstrations: {len(suites)} suites x {cfg.scenes} sampled scenes a task, the scripted reference "
          f"policy, DART noise {cfg.noise} on {cfg.noisy_fraction:.0%} of the scenes, {args.workers} workers -> {out}", flush=True)

    def progress(suite, task_id, c):
        print(f"  {suite}-t{task_id:02d}: kept {c['kept']}/{c['played']} (failed {c['failed']}, refused {c['refused']}, "
              f"errors {c['errors']}; noisy kept {c['kept_noisy']}/{c['played_noisy']}), {c['frames']} frames, "
              f"{c['seconds']:.0f} s" + (f"; first error: {c['first_error']}" if c.get("first_error") else ""), flush=True)

    summary = collect(out, suites, cfg, workers=args.workers, progress=progress)
    t = summary["totals"]
    print(f"demonstrations: kept {t['kept']}/{t['played']} episodes ({t['frames']} frames; failed {t['failed']}, "
          f"refused {t['refused']}, errors {t['errors']}; with noise kept {t['kept_noisy']}/{t['played_noisy']}) "
          f"in {summary['seconds']:.0f} s", flush=True)
    return summary


def _collect_demos(args) -> int:
    _collect(args, Path(args.out))
    return 0


def _collect_recovery(args) -> int:
    from bridgelang.demos.recovery import RecoveryConfig, collect_recovery
    from bridgelang.envs.suites import check_suite

    suites = [check_suite(s) for s in args.suites.split(",")]
    cfg = RecoveryConfig(checkpoint=args.checkpoint, scenes=args.scenes, seed=args.demo_seed, replan=args.replan,
                         sim=args.sim)
    print(f"recovery demonstrations: {len(suites)} suites x {cfg.scenes} sampled scenes a task; the learned-state "
          f"policy ({cfg.checkpoint or 'the shipped checkpoint'}) plays, the scripted reference policy takes over "
          f"and is recorded; {args.workers} workers -> {args.out}", flush=True)

    def progress(suite, task_id, c):
        print(f"  {suite}-t{task_id:02d}: kept {c['kept']}/{c['played']} (switched at a missed grasp "
              f"{c['switched_missed_grasp']}, at random {c['switched_random']}; no switch: learner succeeded "
              f"{c['learner_succeeded']}, let go {c['learner_let_go']}, none {c['no_switch']}; expert failed "
              f"{c['failed']}, refused {c['refused']}, errors {c['errors']}), {c['frames']} frames, {c['seconds']:.0f} s"
              + (f"; first error: {c['first_error']}" if c.get("first_error") else ""), flush=True)

    summary = collect_recovery(Path(args.out), suites, cfg, workers=args.workers, progress=progress)
    t = summary["totals"]
    print(f"recovery: kept {t['kept']}/{t['played']} scenes ({t['frames']} frames; switched {t['switched_missed_grasp']} "
          f"at a missed grasp, {t['switched_random']} at random; learner succeeded first {t['learner_succeeded']}, "
          f"let go first {t['learner_let_go']}) in {summary['seconds']:.0f} s", flush=True)
    return 0


def _train_policy(args) -> int:
    import time

    from bridgelang.policies.learned.checkpoint import DEFAULT, WEIGHTS
    from bridgelang.policies.learned.model import ModelConfig
    from bridgelang.policies.learned.train import TrainConfig, train

    roots, out = [Path(d) for d in args.data.split(",")], Path(args.out) if args.out else DEFAULT
    data = roots[0]
    for extra in roots[1:]:
        if not (extra / "meta" / "info.json").exists():
            raise SystemExit(f"train-policy: {extra} holds no data set (meta/info.json); only the first --data folder "
                             "is collected when absent")
    collect_s = None
    if not (data / "meta" / "info.json").exists():
        t0 = time.perf_counter()
        _collect(args, data)
        collect_s = time.perf_counter() - t0
    else:
        print(f"using the demonstrations in {', '.join(map(str, roots))} (remove {data} to collect it again)")
    meta = train(roots if len(roots) > 1 else data, out,
                 ModelConfig(chunk=args.chunk, d_model=args.d_model, layers=args.layers, ff=2 * args.d_model,
                             prev_action=args.prev_action),
                 TrainConfig(epochs=args.epochs, seed=args.seed, threads=args.threads, batch=args.batch, lr=args.lr),
                 init=Path(args.init) if args.init else None)
    size = (out / WEIGHTS).stat().st_size
    print(f"train-policy: data collection {'%.0f s' % collect_s if collect_s is not None else 'skipped (reused)'}, "
          f"training {meta['train_seconds']:.0f} s, checkpoint {out} ({size / 1e6:.2f} MB, {meta['parameters']:,} "
          f"parameters, seed {args.seed})")
    return 0


def _demo_args(p) -> None:
    p.add_argument("--suites", default="libero_spatial,libero_object,libero_goal,libero_10")
    p.add_argument("--scenes", type=int, default=20, help="sampled scenes played per task (default 20)")
    p.add_argument("--demo-seed", type=int, default=0, help="seeds the sampled scenes and the noise (default 0)")
    p.add_argument("--noise", type=float, default=0.1, help="std of the DART noise on the motion deltas (default 0.1)")
    p.add_argument("--noisy-fraction", type=float, default=0.5, help="share of the scenes played with noise (0.5)")
    p.add_argument("--workers", type=int, default=2, help="processes, one pinned core each (default 2)")
    p.add_argument("--sim", default=DEFAULT_SIM, choices=list(SIM_PATHS))


def _planner_args(p) -> None:
    p.add_argument("--planner", default="scene", help="planner backend name (default: scene)")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE", help="planner option, repeatable")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bridgelang", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("tasks", help="list the tasks of suites")
    p.add_argument("--suite", action="append", help="suite name (repeatable)")
    p.set_defaults(func=_tasks)
    p = sub.add_parser("suites", help="list every suite the installed LIBERO provides")
    p.set_defaults(func=_suites)
    p = sub.add_parser("merge", help="join shards or partial runs of one configuration into one run")
    p.add_argument("runs", nargs="+", help="reports/<run-id> directories")
    p.add_argument("--out", required=True, help="the merged run's directory (new)")
    p.set_defaults(func=_merge)
    p = sub.add_parser("launch", help="run N shards of `pytest bench` with submitit (Slurm or local) and merge them")
    p.add_argument("--executor", default="local", choices=["local", "slurm"])
    p.add_argument("--shards", type=int, required=True)
    p.add_argument("--run-id", help="the merged run's id (default: timestamp + random)")
    p.add_argument("--reports-dir", default="reports")
    p.add_argument("--partition", help="Slurm partition")
    p.add_argument("--cpus-per-task", type=int, help="Slurm cpus per task")
    p.add_argument("--timeout-min", type=int, help="per-shard time limit in minutes (default 1440)")
    p.add_argument("bench_args", nargs=argparse.REMAINDER, help="after --: the `pytest bench` options, e.g. -- --suites libero_goal")
    p.set_defaults(func=_launch)
    p = sub.add_parser("replay", help="play a recorded case again (camera on), check outcome and trajectory hash")
    p.add_argument("run", help="reports/<run-id>")
    p.add_argument("case_id", help="e.g. libero_goal-t03-i07-s7-none")
    p.add_argument("--video", help="write the agentview camera to this MP4")
    p.set_defaults(func=_replay)
    p = sub.add_parser("versions", help="print the simulator and package versions results record")
    p.set_defaults(func=_versions)
    p = sub.add_parser("summary", help="print the results table of a run")
    p.add_argument("run", help="reports/<run-id> or its episodes.jsonl")
    p.set_defaults(func=_summary)
    p = sub.add_parser("compare", help="pair two runs' outcomes on their shared cases (flips, McNemar, same trajectories)")
    p.add_argument("reference", help="reports/<run-id> of the reference run, e.g. played with --sim stock")
    p.add_argument("other", help="reports/<run-id> of the run compared with it")
    p.set_defaults(func=_compare)
    p = sub.add_parser("table", help="write the per-task table of one or more runs as JSON and markdown")
    p.add_argument("run", nargs="+", help="reports/<run-id> (several runs: each case may be in one only)")
    p.add_argument("--modes", help="only these modes, comma-separated (default: all in the runs)")
    p.add_argument("--out", required=True, help="output path without suffix, e.g. baselines/scripted-none")
    p.add_argument("--commit", help="the commit the run's code was at, if run.json does not record it")
    p.set_defaults(func=_table)
    p = sub.add_parser("plan", help="pre-generate a suite's plans into the plan cache (resumable)")
    p.add_argument("--suite", required=True)
    p.add_argument("--episodes", type=int, default=50, help="init states 0..N-1 (default 50)")
    p.add_argument("--cache", default="reports/plan_cache.sqlite", help="the bench's plan cache")
    p.add_argument("--agree-with", metavar="RUN_DIR", help="a bench run (reports/<run-id>) whose cleaned episodes' "
                   "plans the new ones are compared with, case by case (e.g. the teacher's)")
    p.add_argument("--frames", help="keep the rendered first frames here and reuse them: planning the same cases "
                   "with another image planner renders nothing (not for privileged planners such as scene)")
    p.add_argument("--protocol", default="openvla")
    p.add_argument("--seed", type=int, default=7, help="the cases' seed, which seeds their scenes (default 7)")
    p.add_argument("--sim", default=DEFAULT_SIM, choices=list(SIM_PATHS), help="simulator path, as the bench's --sim")
    _planner_args(p)
    p.set_defaults(func=_plan)
    p = sub.add_parser("serve-planner", help="serve a planner on an OpenAI-compatible /v1/chat/completions route")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--model-name", default="planner", help="the model id the server reports")
    p.add_argument("--max-body-mb", type=int, default=32, help="larger request bodies get 413 (default 32)")
    p.add_argument("--max-queue", type=int, default=16, help="requests waiting for the backend before 429 (default 16)")
    _planner_args(p)
    p.set_defaults(func=_serve_planner)
    p = sub.add_parser("serve-policy", help="serve a policy on OpenVLA's /act route (or openpi's websocket protocol), "
                                            "batching concurrent requests")
    p.add_argument("name", help="a servable policy: standin-image, openvla-local")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--protocol", default="http", choices=("http", "websocket"),
                   help="http: OpenVLA's POST /act with json-numpy; websocket: openpi's msgpack-numpy framing")
    p.add_argument("--max-batch", type=int, default=8, help="largest batch of concurrent requests per model call")
    p.add_argument("--max-wait-ms", type=float, default=2.0, help="how long a batch waits for more requests (ms)")
    p.add_argument("--path", help="checkpoint folder (openvla-local), same as --policy-option path=")
    p.add_argument("--trust-remote-code", action="store_true",
                   help="let the checkpoint's own model code run (openvla-local needs it; read that code first)")
    p.add_argument("--policy-option", action="append", default=[], metavar="KEY=VALUE", help="policy option, repeatable")
    p.set_defaults(func=_serve_policy)
    p = sub.add_parser("collect-demos", help="play the scripted reference policy on freshly sampled scenes into a "
                                             "LeRobot-layout data set (never the evaluation init states)")
    p.add_argument("--out", default="data/demos", help="the data set folder (default data/demos)")
    _demo_args(p)
    p.set_defaults(func=_collect_demos)
    p = sub.add_parser("collect-recovery", help="recovery demonstrations: the learned-state policy plays freshly "
                                                "sampled scenes and the scripted reference policy takes over")
    p.add_argument("--out", default="data/recovery", help="the data set folder (default data/recovery)")
    p.add_argument("--checkpoint", default="", help="the learner (default: the shipped checkpoint)")
    p.add_argument("--replan", type=int, default=6, help="the learner's replan, as evaluated (default 6)")
    p.add_argument("--suites", default="libero_spatial,libero_object,libero_goal,libero_10")
    p.add_argument("--scenes", type=int, default=20, help="sampled scenes per task (default 20)")
    p.add_argument("--demo-seed", type=int, default=0, help="seeds the sampled scenes and the switch steps (default 0)")
    p.add_argument("--workers", type=int, default=2, help="processes, one pinned core each (default 2)")
    p.add_argument("--sim", default=DEFAULT_SIM, choices=list(SIM_PATHS))
    p.set_defaults(func=_collect_recovery)
    p = sub.add_parser("train-policy", help="train the learned-state policy (collecting its demonstrations first "
                                            "if --data holds none)")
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
    p.add_argument("--seed", type=int, default=0, help="initialisation, split and batch order (default 0)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: more spin on small batches)")
    _demo_args(p)
    p.set_defaults(func=_train_policy)
    p = sub.add_parser("gate", help="gate a run against the recorded baseline of its configuration (exit 1 on a regression)")
    p.add_argument("run", help="reports/<run-id>")
    _gate_args(p)
    p.set_defaults(func=_gate)
    p = sub.add_parser("baseline", help="recorded baselines")
    bsub = p.add_subparsers(dest="baseline_command", required=True)
    q = bsub.add_parser("update", help="write or overwrite the baselines of a run's configuration, printing the change")
    q.add_argument("run", help="reports/<run-id>")
    q.add_argument("--baselines", default="baselines", help="baselines directory (default: baselines)")
    q.add_argument("--replace", action="store_true",
                   help="delete the baselines this one supersedes (same name, another config hash)")
    q.set_defaults(func=_baseline_update)
    p = sub.add_parser("dataset", help="build Bridge-CoT records with a teacher planner, re-apply the checks to a build (recheck), or summarise its review")
    p.add_argument("action", choices=("build", "review", "recheck"))
    p.add_argument("--out", required=True, help="the data set's directory (records.jsonl, dropped.jsonl, README.md, review.html)")
    p.add_argument("--source", default="bridge_raw", choices=("bridge_raw", "rlds", "lerobot", "libero_scenes"))
    p.add_argument("--root", help="bridge_raw: the BridgeData V2 raw directory (trajectory folders with images0/, "
                   "lang.txt); rlds: a TFDS data set's directory (its *.tfrecord-* shards); lerobot: a LeRobot data "
                   "set's root (meta/info.json)")
    p.add_argument("--camera", help="bridge_raw: which camera's frames (default images0); rlds: which "
                   "steps/observation/ image (image_1 -> steps/observation/image_1); lerobot: which image or video "
                   "feature (default the first)")
    p.add_argument("--split", default="train", help="rlds: which split's shards (default train)")
    p.add_argument("--image-key", default="", help="rlds: the image feature (default steps/observation/image_0 "
                   "or steps/observation/image)")
    p.add_argument("--instruction-key", default="", help="rlds: the instruction feature (default "
                   "steps/language_instruction or steps/observation/natural_language_instruction)")
    p.add_argument("--suites", default="libero_spatial,libero_object,libero_goal,libero_10", help="libero_scenes: suites")
    p.add_argument("--scenes", type=int, default=10, help="libero_scenes: sampled scenes per task (default 10)")
    p.add_argument("--seed", type=int, default=0, help="samples each episode's frame and the review sample (default 0)")
    p.add_argument("--review-fraction", type=float, default=0.05, help="share of kept records on the review sheet")
    p.add_argument("--cache", help="the teacher's plan cache (default <out>/teacher_cache.sqlite): what makes a build resumable")
    p.add_argument("--verdicts", help="review: the verdicts.json the review sheet exported")
    _planner_args(p)
    p.set_defaults(func=_dataset)
    p = sub.add_parser("train", help="fine-tune the planner on Bridge-CoT records (weighted objects:relations:subgoals loss)")
    p.add_argument("--data", required=True, help="a dataset build's directory (records.jsonl)")
    p.add_argument("--model", required=True, help="the model to start from: a transformers directory (e.g. Qwen2.5-VL-3B), "
                   "or `tiny`: a random-init Qwen2.5-VL built here, its tokenizer trained on --data (not pretrained)")
    p.add_argument("--tiny-hidden", type=int, default=128, help="--model tiny: hidden size (default 128)")
    p.add_argument("--tiny-layers", type=int, default=4, help="--model tiny: decoder layers (default 4)")
    p.add_argument("--tiny-vocab", type=int, default=2000, help="--model tiny: tokenizer vocabulary (default 2000)")
    p.add_argument("--out", required=True, help="checkpoint/ (resumable), final/ (loads as the hf planner), train_summary.json")
    p.add_argument("--weights", default="1:1:2", help="token loss weights objects:relations:subgoals (default 1:1:2)")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-fraction", type=float, default=0.1, help="held-out share of the records (default 0.1)")
    p.add_argument("--save-every", type=int, default=50)
    p.add_argument("--max-new-tokens", type=int, default=128, help="generation length of the held-out evaluation")
    p.add_argument("--lora", action="store_true", help="train LoRA adapters (needs peft), merged into final/")
    p.add_argument("--with-qc-drops", action="store_true",
                   help="also train on the records only QC dropped (the strict parser accepted them)")
    p.set_defaults(func=_train)
    p = sub.add_parser("report", help="write a run's markdown and self-contained HTML report with plots")
    p.add_argument("runs", nargs="+", help="reports/<run-id> (several: their records are reported together)")
    p.add_argument("--out", help="output directory (default: the first run's directory)")
    p.add_argument("--baselines", default="baselines", help="where the published tables are (default: baselines)")
    p.add_argument("--suites", help="report only these suites, comma-separated (default: all in the runs)")
    p.set_defaults(func=_report)
    return parser


def _gate_args(p) -> None:
    from bridgelang.analysis.gate import GateSettings

    d = GateSettings()
    p.add_argument("--baselines", default="baselines", help="baselines directory (default: baselines)")
    p.add_argument("--strict", action="store_true", help="also fail on any flipped paired episode (deterministic policies)")
    p.add_argument("--against", metavar="CONFIG_HASH", help="gate against the baselines of another configuration")
    p.add_argument("--alpha", type=float, default=d.alpha, help=f"significance level after Holm (default {d.alpha})")
    p.add_argument("--min-effect", type=float, default=d.min_effect,
                   help=f"smallest drop in success rate that counts, 0-1 (default {d.min_effect})")
    p.add_argument("--max-error-rate", type=float, default=d.max_error_rate,
                   help=f"largest share of episodes ending in an error per suite (default {d.max_error_rate})")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"bridgelang: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
