"""A report's page: sections under one title, with a table of contents, as markdown and as one
self-contained HTML file. Long lists sit behind a collapsed ``<details>`` element so that the
page stays readable; nothing is dropped from them."""

from __future__ import annotations

import html
from dataclasses import dataclass

COLLAPSE_OVER = 12  # a list longer than this starts collapsed


@dataclass
class Section:
    """One part of a page: ``id`` is its anchor, ``title`` its heading and its contents entry."""

    id: str
    title: str
    html: str
    markdown: str


CSS = ("body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;margin:.5em 0}"
       "td,th{border:1px solid #bbb;padding:3px 6px;font-size:13px;vertical-align:top}th{background:#eee}"
       ".note{font-size:12px;color:#555}img{max-width:100%;border:1px solid #ddd;margin:.5em 0}"
       "pre{background:#f6f6f6;padding:1em;font-size:12px;overflow-x:auto}"
       "nav#contents{background:#f8f8f8;border:1px solid #ddd;padding:.5em 1.5em;margin:1em 0}nav#contents h2{font-size:18px}"
       "nav#contents ol{columns:2;margin:.3em 0}nav#contents li{font-size:14px;margin:2px 0}"
       "details{margin:.4em 0}summary{cursor:pointer;font-size:14px}figure{margin:.5em 0}"
       "figcaption{font-size:12px;color:#555}.figures{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}"
       ".records{columns:2}.records details{break-inside:avoid}:target{outline:2px solid #e80}")


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def html_table(headers: list[str], rows: list[list], raw: bool = False) -> str:
    """A table; ``raw`` cells are HTML already (links), the others are escaped."""
    cell = (lambda c: str(c)) if raw else esc
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{cell(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def collapsible(summary: str, body: str, n_items: int, anchor: str | None = None) -> str:
    """``body`` behind a ``<details>`` headed ``summary``, open when it holds few items."""
    opened = " open" if n_items <= COLLAPSE_OVER else ""
    ident = f" id='{esc(anchor)}'" if anchor else ""
    return f"<details{ident}{opened}><summary>{esc(summary)}</summary>{body}</details>"


def written_by(command: str, commit: str) -> tuple[str, str]:
    """The line naming the command and the commit that wrote a page, as (markdown, HTML)."""
    return (f"Written by `{command}` at commit {commit}.",
            f"<p>Written by <code>{esc(command)}</code> at commit {esc(commit)}.</p>")


def md_collapsible(summary: str, body: str) -> str:
    """GitHub's markdown renders the same ``<details>``; the blank lines keep ``body`` markdown."""
    return f"<details><summary>{html.escape(summary)}</summary>\n\n{body}\n\n</details>"


# A link to a collapsed element (a flipped episode's record) opens it: the reader lands on what they followed
OPEN_TARGET = ("<script>function openTarget(){const t=document.getElementById(decodeURIComponent(location.hash.slice(1)));"
               "if(t&&t.tagName==='DETAILS')t.open=true}addEventListener('hashchange',openTarget);openTarget()</script>")


def html_page(title: str, intro: list[str], sections: list[Section]) -> str:
    contents = "".join(f"<li><a href='#{esc(s.id)}'>{esc(s.title)}</a></li>" for s in sections)
    nav = f"<nav id='contents'><h2>Contents</h2><ol>{contents}</ol></nav>" if sections else ""
    body = "".join(f"<section id='{esc(s.id)}'><h3>{esc(s.title)}</h3>{s.html}</section>" for s in sections)
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{esc(title)}</title>"
            f"<style>{CSS}</style></head><body><h1>{esc(title)}</h1>{''.join(intro)}{nav}{body}{OPEN_TARGET}</body></html>\n")


def markdown_page(title: str, intro: list[str], sections: list[Section]) -> str:
    parts = [f"# {title}", *intro] + [f"### {s.title}\n\n{s.markdown}".rstrip() for s in sections]
    return "\n\n".join(parts) + "\n"
