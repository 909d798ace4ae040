"""Two results folders side by side: ``drape compare RUN_A RUN_B``.

Reads what every run writes - ``history.csv``, ``summary.json`` (with its per-ply rows), the
formed plies ``structural/ply_<name>.vtu`` - and writes into the output folder:

  compare.md / compare.html   the differences of the summaries (every number that differs,
                              with B - A and the relative change) and the figures
  force_stroke.png            tool forces against the stroke, A solid, B dashed
  shear_stroke.png            max shear angle against the stroke
  draw_in.png                 formed outlines of every ply in plan view, both runs over the
                              initial outline
  shear_distribution.png      area-weighted distribution of the shear angle per ply

Bookkeeping keys (finish time, case digest, timings of single solver phases, versions) are
left out of the difference list unless ``everything=True``. Serial (rank 0 of any run).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from drape_fenicsx.postprocess.gather import PlyMesh
from drape_fenicsx.postprocess.page import md_table, write_page
from drape_fenicsx.postprocess.render import plot_outlines
from drape_fenicsx.postprocess.vtu import read_ply

SKIP = ("finished_utc", "case_digest", "timings_s", "versions", "results_directory", "wall_time_note",
        "plies.draw_in_edges")


class RunFolder:
    """What ``drape compare`` reads from one results folder."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise FileNotFoundError(f"{self.path}: not a results folder")
        self.summary = _json(self.path / "summary.json")
        self.status = _json(self.path / "status.json")
        if not self.summary and not self.status:
            raise FileNotFoundError(f"{self.path}: neither summary.json nor status.json (not a results folder)")
        if "plies" not in self.summary:  # a failed run: the report's table of its last state
            self.summary["plies"] = _json(self.path / "report_summary.json").get("plies", [])
        self.history = _history(self.path / "history.csv")
        self.label = self.path.name

    def plies(self) -> list[PlyMesh]:
        out = []
        for f in sorted((self.path / "structural").glob("ply_*.vtu")):
            pts, tri, pdata, cdata = read_ply(f)
            u = pdata.get("displacement_mm", np.zeros_like(pts))
            out.append(PlyMesh(name=f.stem[4:], file_name=f.stem[4:], points=pts, reference=pts - u, triangles=tri,
                               node_ids=pdata.get("node_id", np.arange(len(pts))),
                               cell_ids=cdata.get("element_id", np.arange(len(tri))),
                               cell_ply=np.zeros(len(tri), dtype=np.int64), point_data=pdata, cell_data=cdata))
        order = {r.get("ply"): i for i, r in enumerate(self.summary.get("plies", []))}  # bottom to top
        return sorted(out, key=lambda p: order.get(p.name, len(order)))


def _json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {}


def _history(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(fh)]


def flatten(d, prefix: str = "") -> dict:
    """Nested dicts / lists of a summary as {dotted key: scalar}; per-ply rows keyed by ply name."""
    out = {}
    if isinstance(d, dict):
        items = d.items()
    elif isinstance(d, list) and d and all(isinstance(r, dict) and "ply" in r for r in d):
        items = ((r["ply"], {k: v for k, v in r.items() if k != "ply"}) for r in d)
    elif isinstance(d, list):
        items = ((str(i), v) for i, v in enumerate(d))
    else:
        return {prefix: d}
    for k, v in items:
        key = f"{prefix}.{k}" if prefix else str(k)
        out.update(flatten(v, key) if isinstance(v, (dict, list)) else {key: v})
    return out


def _skipped(key: str) -> bool:
    parts = key.split(".")
    return any(key == s or key.startswith(s + ".") or (parts[0] == "plies" and len(parts) > 2
                                                         and f"plies.{parts[2]}" == s) for s in SKIP)


def summary_differences(a: dict, b: dict, rel_tol: float = 1e-9, everything: bool = False) -> list[dict]:
    """Every key whose value differs between summaries a and b (or is in one only)."""
    fa, fb = flatten(a), flatten(b)
    rows = []
    for key in list(dict.fromkeys(list(fa) + list(fb))):
        if not everything and _skipped(key):
            continue
        va, vb = fa.get(key), fb.get(key)
        num = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (va, vb))
        if num:
            if math.isclose(va, vb, rel_tol=rel_tol, abs_tol=1e-12):
                continue
            d = vb - va
            rows.append({"key": key, "a": va, "b": vb, "diff": d, "rel": d / abs(va) if va else None})
        elif va != vb:
            rows.append({"key": key, "a": va, "b": vb, "diff": None, "rel": None})
    return rows


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def differences_table(rows) -> list[list[str]]:
    return [[r["key"], _fmt(r["a"]), _fmt(r["b"]), _fmt(r["diff"]),
             "-" if r["rel"] is None else f"{100 * r['rel']:+.2f} %"] for r in rows]


def _overlay(path, runs, keys, ylabel, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=120)
    for r, (run, style) in enumerate(zip(runs, ("-", "--"))):
        s = [h.get("stroke_mm", np.nan) for h in run.history]
        for j, k in enumerate(keys):
            if any(k in h for h in run.history):
                ax.plot(s, [h.get(k, np.nan) for h in run.history], style, color=f"C{j}",
                        label=f"{k.replace('_force_N', '').replace('_deg', '')}: {run.label}")
    ax.set_xlabel("stroke [mm]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _shear_distribution(path, runs_plies, labels):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [p.name for p in runs_plies[0]]
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.4), dpi=110, squeeze=False)
    for ax, name in zip(axes[0], names):
        for r, plies in enumerate(runs_plies):
            ply = next((p for p in plies if p.name == name), None)
            if ply is None or "shear_angle_deg" not in ply.cell_data:
                continue
            x = ply.points[ply.triangles]
            area = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
            ax.hist(np.abs(ply.cell_data["shear_angle_deg"]), bins=np.linspace(0, 60, 31), weights=area / area.sum(),
                    histtype="step", lw=1.6, color=f"C{r}", label=labels[r])
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("|shear angle| [deg]")
        ax.set_ylabel("area fraction")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def compare_runs(run_a, run_b, output=None, everything: bool = False) -> dict:
    """Compare two results folders (module docstring); returns paths and the difference rows."""
    a, b = RunFolder(run_a), RunFolder(run_b)
    if a.label == b.label:
        a.label, b.label = f"A ({a.path})", f"B ({b.path})"
    out = Path(output) if output else Path("results") / f"compare_{a.path.name}_vs_{b.path.name}"
    out.mkdir(parents=True, exist_ok=True)
    rows = summary_differences(a.summary, b.summary, everything=everything)
    figures = {}
    forces = list(dict.fromkeys(k for run in (a, b) for h in run.history[:1] for k in h
                                if k.endswith("_force_N") and k not in ("damping_force_N", "inertia_force_N")))
    if a.history or b.history:
        _overlay(out / "force_stroke.png", (a, b), forces, "force [N]", "tool force vs stroke (A solid, B dashed)")
        figures["Tool force vs stroke"] = "force_stroke.png"
        _overlay(out / "shear_stroke.png", (a, b), ["max_shear_angle_deg"], "max shear angle [deg]",
                 "max shear angle vs stroke (A solid, B dashed)")
        figures["Max shear angle vs stroke"] = "shear_stroke.png"
    pa, pb = a.plies(), b.plies()
    if pa and pb:
        plot_outlines(out / "draw_in.png", [(a.label, pa), (b.label, pb)],
                      title="draw-in: formed outlines in plan view")
        figures["Draw-in: formed outlines"] = "draw_in.png"
        _shear_distribution(out / "shear_distribution.png", [pa, pb], [a.label, b.label])
        figures["Shear angle distribution"] = "shear_distribution.png"
    status = [f"- A: `{a.path}` ({a.status.get('status', '?')})", f"- B: `{b.path}` ({b.status.get('status', '?')})"]
    md = [f"# Comparison: {a.path.name} vs {b.path.name}", ""] + status + ["", "## Differences of the summaries", ""]
    md += [md_table(["key", "A", "B", "B - A", "relative"], differences_table(rows)) if rows
           else "The summaries agree (to a relative 1e-9).", ""]
    for title, f in figures.items():
        md += [f"## {title}", "", f"![{title}]({f})", ""]
    paths = write_page(out, "compare", "\n".join(md), f"{a.path.name} vs {b.path.name}")
    paths.update({"directory": out, "differences": rows, "figures": {k: out / f for k, f in figures.items()}})
    return paths


def print_differences(rows, file=None, width: int = 44):
    """The difference rows as a plain-text table (what ``drape compare`` prints)."""
    import sys

    file = file or sys.stdout
    if not rows:
        print("the summaries agree (to a relative 1e-9)", file=file)
        return
    head = ["key", "A", "B", "B - A", "relative"]
    table = [head] + differences_table(rows)
    w = [min(max(len(r[i]) for r in table), width if i == 0 else 24) for i in range(len(head))]
    for r in table:
        print("  ".join(c[: w[i]].ljust(w[i]) if i == 0 else c[: w[i]].rjust(w[i]) for i, c in enumerate(r)),
              file=file)
