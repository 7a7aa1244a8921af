"""The human review of a Bridge-CoT build: a seeded sample in one self-contained HTML sheet
(image, task, text, a verdict and a note per item; "Export verdicts" downloads them as JSON), and
the verdicts read back and summarised (``bridgelang dataset review``)."""

from __future__ import annotations

import base64
import html
import io
import json
from collections import Counter
from pathlib import Path

VERDICTS = ("accept", "fix", "reject")
_SCRIPT = """
function exportVerdicts() {
  const rows = [...document.querySelectorAll('[data-id]')].map(el => ({
    id: el.dataset.id, verdict: el.querySelector('select').value, note: el.querySelector('input').value}));
  const blob = new Blob([JSON.stringify({verdicts: rows}, null, 1)], {type: 'application/json'});
  const a = document.createElement('a'); a.href = URL.createObjectURL(blob); a.download = 'verdicts.json'; a.click();
}"""


def thumbnail(path: str | None, size: int = 192) -> str:
    if not path or not Path(path).exists():
        return ""
    from PIL import Image

    img = Image.open(path).convert("RGB")
    img.thumbnail((size, size))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=85)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode()


def sheet_html(records: list[dict]) -> str:
    options = "".join(f"<option>{v}</option>" for v in ("", *VERDICTS))
    items = []
    for r in records:
        src = thumbnail(r.get("image"))
        img = f"<img src='{src}' alt='frame'>" if src else "<p>(no image)</p>"
        items.append(f"<div class='item' data-id='{html.escape(r['id'])}'>{img}<div><p><b>{html.escape(r['id'])}</b></p>"
                     f"<p>Task: {html.escape(r['task'])}</p><pre>{html.escape(r['text'])}</pre>"
                     f"<label>verdict <select>{options}</select></label> <label>note <input size='50'></label></div></div>")
    return ("<!doctype html><html><head><meta charset='utf-8'><title>Bridge-CoT review</title><style>"
            "body{font-family:sans-serif;margin:2em}.item{display:flex;gap:1em;border-bottom:1px solid #ccc;padding:1em 0}"
            "pre{white-space:pre-wrap;max-width:60em}</style></head><body>"
            f"<h1>Bridge-CoT review: {len(records)} items</h1><p>Give each item a verdict (accept: correct and "
            "grounded in the image; fix: right structure, wrong content; reject), then export.</p>"
            "<button onclick='exportVerdicts()'>Export verdicts</button>" + "".join(items) +
            f"<script>{_SCRIPT}</script></body></html>")


def summarise(sample_ids: list[str], verdicts_path: str | Path) -> dict:
    """Counts per verdict over the sheet's items; items without a verdict are counted, not guessed."""
    data = json.loads(Path(verdicts_path).read_text(encoding="utf-8"))
    rows = data["verdicts"] if isinstance(data, dict) else data
    given = {r["id"]: (r.get("verdict") or "").strip() for r in rows}
    unknown = sorted(set(given) - set(sample_ids))
    if unknown:
        raise ValueError(f"{verdicts_path}: verdicts for items not in the review sample: {', '.join(unknown[:5])}")
    bad = sorted({v for v in given.values() if v and v not in VERDICTS})
    if bad:
        raise ValueError(f"{verdicts_path}: unknown verdicts {bad}; expected one of {', '.join(VERDICTS)}")
    counts = Counter(given.get(i) or "no verdict" for i in sample_ids)
    reviewed = sum(n for v, n in counts.items() if v != "no verdict")
    return {"sample": len(sample_ids), "reviewed": reviewed, "counts": dict(counts),
            "accept_rate": round(counts.get("accept", 0) / reviewed, 4) if reviewed else None}
