"""HTML pages from Markdown: one template for every report the package writes.

A report is written once, as Markdown (readable as text, rendered by any Markdown viewer),
and turned into a self-contained HTML page (``markdown`` package, "tables" extension) with
one stylesheet: tables scroll sideways inside the page instead of overflowing it, figures
scale to the page width, numbers are right-aligned. Figures are referenced by relative
path, so the folder can be moved or zipped as a whole.

    write_page(directory, "report", markdown_text, title)   # report.md + report.html
"""

from __future__ import annotations

import html
import os
from pathlib import Path

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; line-height: 1.45;
       max-width: 1280px; margin: 0 auto; padding: 1em 1.5em 3em; color: #1d1d1d; }
h1 { font-size: 1.6em; border-bottom: 2px solid #2b5d8a; padding-bottom: 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.8em; color: #2b5d8a; }
h3 { font-size: 1.05em; }
.table { overflow-x: auto; margin: 0.6em 0 1em; }
table { border-collapse: collapse; font-size: 0.92em; }
th, td { border: 1px solid #c8c8c8; padding: 3px 8px; }
th { background: #eef3f8; text-align: left; }
td { text-align: right; font-variant-numeric: tabular-nums; }
td:first-child { text-align: left; }
img { max-width: 100%; height: auto; display: block; margin: 0.4em 0; }
code { background: #f2f2f2; padding: 0 3px; }
"""


def markdown_to_html(text: str, title: str) -> str:
    """A complete HTML page of Markdown ``text`` (headings, lists, tables, images, emphasis)."""
    import markdown

    body = markdown.markdown(text, extensions=["tables", "sane_lists"], output_format="html")
    body = body.replace("<table>", '<div class="table"><table>').replace("</table>", "</table></div>")
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{html.escape(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n")


def _write(path: Path, text: str):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_page(directory, stem: str, text: str, title: str) -> dict:
    """``<stem>.md`` and ``<stem>.html`` in ``directory``; returns {"markdown": path, "html": path}."""
    directory = Path(directory)
    paths = {"markdown": directory / f"{stem}.md", "html": directory / f"{stem}.html"}
    _write(paths["markdown"], text)
    _write(paths["html"], markdown_to_html(text, title))
    return paths


def md_table(header, rows) -> str:
    """A Markdown table; cells are converted with str() and '|' escaped."""
    def cell(v):
        return str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)
