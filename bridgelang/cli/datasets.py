"""Bridge-CoT: ``dataset build|review|recheck`` and ``train`` (the planner's weighted fine-tune)."""

from __future__ import annotations

import json
from pathlib import Path

from tqdm import tqdm

from bridgelang.cli.common import add, build_planner, planner_args
from bridgelang.core.case import MAIN_SUITES
from bridgelang.cot import tiny
from bridgelang.cot.build import BuildConfig, Builder, recheck, review_sample
from bridgelang.cot.review import summarise
from bridgelang.cot.sources import SOURCES, reader_for
from bridgelang.cot.train import TrainConfig, Trainer, parse_weights, training_records
from bridgelang.planners.cache import PlanCache


def add_parsers(sub) -> None:
    p = add(sub, "dataset", "build Bridge-CoT records with a teacher planner, re-apply the checks to a build "
                            "(recheck), or summarise its review", run_dataset)
    p.add_argument("action", choices=("build", "review", "recheck"))
    p.add_argument("--out", required=True, help="the data set's directory (records.jsonl, dropped.jsonl, README.md, "
                                                "review.html)")
    p.add_argument("--source", default="bridge_raw", choices=SOURCES)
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
    p.add_argument("--suites", default=",".join(MAIN_SUITES), help="libero_scenes: suites")
    p.add_argument("--scenes", type=int, default=10, help="libero_scenes: sampled scenes per task (default 10)")
    p.add_argument("--seed", type=int, default=0, help="samples each episode's frame and the review sample (default 0)")
    p.add_argument("--review-fraction", type=float, default=0.05, help="share of kept records on the review sheet")
    p.add_argument("--cache", help="the teacher's plan cache (default <out>/teacher_cache.sqlite): what makes a build "
                                   "resumable")
    p.add_argument("--verdicts", help="review: the verdicts.json the review sheet exported")
    planner_args(p)
    p = add(sub, "train", "fine-tune the planner on Bridge-CoT records (weighted objects:relations:subgoals loss)",
            run_train)
    p.add_argument("--data", required=True, help="a dataset build's directory (records.jsonl)")
    p.add_argument("--model", required=True, help="the model to start from: a transformers directory (e.g. "
                   "Qwen2.5-VL-3B), or `tiny`: a random-init Qwen2.5-VL built here, its tokenizer trained on --data "
                   "(not pretrained)")
    p.add_argument("--tiny-hidden", type=int, default=128, help="--model tiny: hidden size (default 128)")
    p.add_argument("--tiny-layers", type=int, default=4, help="--model tiny: decoder layers (default 4)")
    p.add_argument("--tiny-vocab", type=int, default=2000, help="--model tiny: tokenizer vocabulary (default 2000)")
    p.add_argument("--out", required=True, help="checkpoint/ (resumable), final/ (loads as the hf planner), "
                                                "train_summary.json")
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


def reader_of(args):
    """The ``dataset build`` source named by ``--source``."""
    return reader_for(args.source, root=args.root, camera=args.camera, split=args.split, image_key=args.image_key,
                      instruction_key=args.instruction_key, suites=args.suites, scenes=args.scenes, seed=args.seed)


def run_dataset(args) -> int:
    """``build``: a source through a teacher into Bridge-CoT records; ``recheck``: the checks
    applied again to a build; ``review``: the exported verdicts of the review sheet, summarised."""
    config = BuildConfig(seed=args.seed, review_fraction=args.review_fraction)
    if args.action == "recheck":
        summary = recheck(args.out, config)
        print(f"{summary['episodes']} episodes re-checked: kept {summary['kept']}, dropped {summary['dropped']} "
              f"{summary['reasons']}; moved {summary['moved']}; card {Path(args.out) / 'README.md'}")
        return 0
    if args.action == "review":
        if not args.verdicts:
            raise ValueError("dataset review needs --verdicts, the file the review sheet exported")
        ids = [r["id"] for r in review_sample(Path(args.out), config)]
        summary = summarise(ids, args.verdicts)
        (Path(args.out) / "review_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        print(f"review of {summary['sample']} sampled records: {summary['reviewed']} reviewed, {summary['counts']}; "
              f"accepted {summary['accept_rate']}")
        return 0
    reader = reader_of(args)
    teacher = PlanCache(build_planner(args), Path(args.cache or Path(args.out) / "teacher_cache.sqlite"))
    with tqdm(desc=f"bridge-cot {reader.name}", unit="episode") as bar:
        summary = Builder(reader, teacher, args.out, config).run(progress=bar)
    print(f"{summary['episodes']} episodes ({summary['resumed_past']} done before this run): kept {summary['kept']}, "
          f"dropped {summary['dropped']} {summary['reasons']}; teacher calls {teacher.calls}, cached {teacher.hits}; "
          f"{summary['build_s']} s; card {Path(args.out) / 'README.md'}")
    return 0


def run_train(args) -> int:
    """Fine-tune the planner on Bridge-CoT records with weighted objects:relations:subgoals loss."""
    config = TrainConfig(weights=parse_weights(args.weights), steps=args.steps, lr=args.lr, seed=args.seed,
                         eval_fraction=args.eval_fraction, save_every=args.save_every, lora=args.lora,
                         max_new_tokens=args.max_new_tokens, with_qc_drops=args.with_qc_drops)
    model = args.model
    if model == "tiny":  # no checkpoint to start from: a random-init one, its tokenizer trained on this data
        model = Path(args.out) / "init"
        if not (model / "config.json").exists():
            size = tiny.TinySize(hidden=args.tiny_hidden, layers=args.tiny_layers, vocab=args.tiny_vocab)
            tiny.build(model, tiny.data_corpus(training_records(args.data, args.with_qc_drops)), size, seed=args.seed)
            print(f"built a tiny random-init Qwen2.5-VL (not pretrained) {size} at {model}")
    trainer = Trainer(model, args.data, args.out, config)
    with tqdm(total=config.steps, initial=trainer.step, desc="train", unit="step") as bar:
        summary = trainer.run(progress=bar)
    curve = " ".join(f"{row['loss']:.3f}" for row in trainer.log[:: max(1, len(trainer.log) // 10)])
    print(f"{summary['steps']} steps on {summary['train_records']} records ({summary['records_used']}) in "
          f"{summary['train_s']} s (resumed: {summary['resumed']}); loss {summary['first_loss']} -> "
          f"{summary['last_loss']} [{curve}]; held out: {summary['eval']}; model {Path(args.out) / 'final'} (loads as "
          f"--planner hf --planner-option model_path={Path(args.out) / 'final'})")
    return 0
