"""The per-task table of one run, or of several runs that cover different cases (the four
suites played as two runs): JSON with the code's commit, the config and the versions, and
markdown, written side by side (``bridgelang table RUN... --out baselines/NAME``)."""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path

from bridgelang.analysis import summary
from bridgelang.core.run import json_ready
from bridgelang.core.store import META, RECORDS, git_commit, read_meta, read_records


def write_table(run_dirs: list[Path], out: Path, modes: list[str] | None = None,
                commit: str | None = None) -> tuple[Path, Path, int]:
    """Write ``out.json`` and ``out.md``; returns their paths and the number of episodes. A case
    in more than one run is refused: a table counts each case once."""
    records, sources = [], []
    for run in map(Path, run_dirs):
        rows = read_records(run / RECORDS)
        if modes:
            rows = [r for r in rows if r.mode in modes]
        meta = read_meta(run) if (run / META).exists() else None
        recorded = meta.commit if meta is not None else None
        config = json_ready(dataclasses.asdict(meta.config)) if meta is not None and meta.config is not None else None
        sources.append({"run": run.name, "commit": commit or recorded or f"{git_commit()} (HEAD when tabled; the run did "
                        "not record one)", "config": config, "episodes": len(rows)})
        records.extend(rows)
    twice = [k for k, n in Counter(r.case_id for r in records).items() if n > 1]
    if twice:
        raise ValueError(f"{len(twice)} cases are in more than one run (first: {twice[0]}); a table counts each case once")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    body = {"source_run": " + ".join(s["run"] for s in sources), "commit": ", ".join(sorted({s["commit"] for s in sources})),
            "config": sources[0]["config"] if len(sources) == 1 else None, "sources": sources,
            "versions": records[0].versions if records else {},
            "labels": summary.labels(records) if records else "", "suites": summary.suite_mode_table(records),
            "tasks": summary.per_task_rows(records)}
    json_path, md_path = out.with_suffix(".json"), out.with_suffix(".md")
    json_path.write_text(json.dumps(body, indent=1) + "\n")
    md = [f"# Per-task results of run {body['source_run']}", "", f"Code: commit `{body['commit']}`. {body['labels']}", "",
          "```", body["suites"], "```", "", summary.per_task_markdown(records), "",
          f"Versions: `{json.dumps(body['versions'])}`", ""]
    md_path.write_text("\n".join(md))
    return json_path, md_path, len(records)
