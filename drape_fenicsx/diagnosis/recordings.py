"""Recordings: documented, versioned file formats for measured curves and fields on a part.

Every recording is a CSV file (one header line, comma separated) plus a TOML sidecar with the
same stem (``speeds.csv`` + ``speeds.toml``). Format ``drape-recording``, version 1.

Curves (``kind = "curves"``): several curves of one test, e.g. the same pull-through test at
three pressures, one CSV with a curve-id column::

    format = "drape-recording"
    version = 1
    kind = "curves"
    test = "friction_rig"                 # which forward model reads it (see forward.*)
    x = "speed_mm_s"                      # CSV column of the abscissa
    y = "force_N"                         # CSV column of the measured quantity
    curve = "curve"                       # CSV column holding the curve id
    sigma = "sigma_N"                     # optional CSV column with per-point noise (units of y)
    order = "run"                         # optional CSV column: when each point was measured (a run
                                          # index or a time stamp); lets the diagnosis see drift or
                                          # wear over the test sequence
    [units]
    x = "mm/s"
    y = "N"
    [noise]                               # optional: sigma_i = sqrt(absolute^2 + (relative y_i)^2)
    relative = 0.03
    absolute = 0.0
    [[curves]]
    id = "p0.10"
    held_out = false                      # true: not fitted, used to test the prediction
    conditions = { pressure_MPa = 0.10, temperature_C = 20.0 }   # names: diagnosis/README.md

Fields (``kind = "field"``): points on the formed part, one quantity per file::

    kind = "field"
    test = "forming"
    quantity = "shear_angle_deg"          # shear_angle_deg | fibre_angle_deg | draw_in_mm | scan | wrinkle
    frame = "formed"                      # formed: measured positions (registration estimated);
                                          # reference: positions on the flat blank (no registration)
    columns = ["x_mm", "y_mm", "z_mm", "value"]  # value absent for scan and wrinkle points
    [units] value = "deg"
    [noise] relative = 0.03               # of the largest |value|; absolute in value units
    conditions = { punch_speed_mm_s = 10.0 }
    held_out = false

A noise level is optional: without one the diagnosis estimates it without a model (differences of
each point to the line through its neighbours, ``noise.estimate``) and says so (significance statements are then only approximate). Every malformed sidecar raises one
``CaseError`` naming the file, the key and the allowed values.

Mapping onto the simulation (``register`` and ``nearest_values``): formed-frame points are
matched to the simulated surface by nearest point after a rigid translation estimated from the
3D-scan points (point-to-plane ICP for a translation, scipy cKDTree); the offset and the RMS
distance before/after are reported.
"""

from __future__ import annotations

import csv
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from drape_fenicsx.case import Strict, _validate
from drape_fenicsx.errors import CaseError

FORMAT, VERSION = "drape-recording", 1
FIELD_QUANTITIES = ("shear_angle_deg", "fibre_angle_deg", "draw_in_mm", "scan", "wrinkle")
TESTS = ("friction_rig", "bias_extension", "cantilever", "forming")
# conditions a forward model cannot default (every curve of such a test must give them)
REQUIRED_CONDITIONS = {"friction_rig": ("pressure_MPa",)}


def _check_conditions(file, test, key, conditions):
    missing = [c for c in REQUIRED_CONDITIONS.get(test, ()) if c not in conditions]
    if missing:
        raise CaseError(file, f"{key}.conditions.{missing[0]}", f"missing condition {missing[0]!r} (a {test} "
                        "recording needs it)", ", ".join(REQUIRED_CONDITIONS[test]) + " (number, in the unit of its name)")


class NoiseSpec(Strict):
    relative: float = Field(0.0, ge=0, le=1, description="0 .. 1 (fraction of |y|, or of max |value| for fields)")
    absolute: float = Field(0.0, ge=0, description=">= 0, units of y")


class UnitsSpec(Strict):
    x: str = ""
    y: str = ""
    value: str = ""


class CurveSpec(Strict):
    id: str = Field(min_length=1, description="a curve id present in the curve column")
    held_out: bool = False
    conditions: dict[str, float] = Field(default_factory=dict, description="name_unit = number")


class CurvesSidecar(Strict):
    format: Literal["drape-recording"]
    version: Literal[1] = Field(description="1")
    kind: Literal["curves"]
    test: Literal["friction_rig", "bias_extension", "cantilever", "forming"]
    x: str = Field(min_length=1, description="a CSV column name")
    y: str = Field(min_length=1, description="a CSV column name")
    curve: str = Field("curve", min_length=1, description="a CSV column name")
    sigma: str | None = Field(None, description="a CSV column name")
    order: str | None = Field(None, description="a CSV column name (run index or time stamp of each point)")
    units: UnitsSpec = UnitsSpec()
    noise: NoiseSpec | None = None
    curves: list[CurveSpec] = Field(min_length=1, description="one [[curves]] table per curve")

    @model_validator(mode="after")
    def _ids(self):
        ids = [c.id for c in self.curves]
        if len(set(ids)) != len(ids):
            raise ValueError("curve ids must be unique")
        return self


class FieldSidecar(Strict):
    format: Literal["drape-recording"]
    version: Literal[1] = Field(description="1")
    kind: Literal["field"]
    test: Literal["forming"] = "forming"
    quantity: Literal["shear_angle_deg", "fibre_angle_deg", "draw_in_mm", "scan", "wrinkle"]
    frame: Literal["formed", "reference"] = "formed"
    columns: list[str] = Field(["x_mm", "y_mm", "z_mm", "value"], min_length=3,
                               description="x_mm, y_mm, z_mm[, value]")
    units: UnitsSpec = UnitsSpec()
    noise: NoiseSpec | None = None
    conditions: dict[str, float] = Field(default_factory=dict, description="name_unit = number")
    held_out: bool = False


@dataclass
class Observation:
    """One measured curve or field, as the diagnosis uses it.

    x: abscissa (curves) or the point index (fields); coords: (n, 3) point positions of fields
    (None for curves); sigma: noise standard deviation per point (None: unknown); order: when
    each point was measured (run index or time stamp; None: not recorded).
    """

    name: str
    x: np.ndarray
    y: np.ndarray
    sigma: np.ndarray | None = None
    conditions: dict = field(default_factory=dict)
    kind: str = "curve"              # curve | field
    quantity: str = "y"
    test: str = ""
    x_label: str = "x"
    y_label: str = "y"
    coords: np.ndarray | None = None
    frame: str = "reference"
    held_out: bool = False
    source: str = ""
    entry: str = ""                  # where in the sidecar it is defined (for error messages)
    order: np.ndarray | None = None

    def __post_init__(self):
        self.x = np.asarray(self.x, float)
        self.y = np.asarray(self.y, float)
        if self.sigma is not None:
            self.sigma = np.broadcast_to(np.asarray(self.sigma, float), self.y.shape).copy()
        if self.coords is not None:
            self.coords = np.asarray(self.coords, float).reshape(-1, 3)
        if self.order is not None:
            self.order = np.broadcast_to(np.asarray(self.order, float), self.y.shape).copy()

    @property
    def size(self) -> int:
        return int(self.y.size)

    def with_values(self, y, sigma=None) -> "Observation":
        import dataclasses

        return dataclasses.replace(self, y=np.asarray(y, float), sigma=self.sigma if sigma is None else sigma)


def noise_sigma(y, noise: NoiseSpec | dict | None, field_scale: bool = False):
    """sigma_i = sqrt(abs^2 + (rel * y_i)^2) (curves) or rel * max|y| (fields); None if unknown."""
    if noise is None:
        return None
    if isinstance(noise, dict):
        noise = NoiseSpec(**noise)
    y = np.asarray(y, float)
    scale = np.full_like(y, np.abs(y).max(initial=0.0)) if field_scale else np.abs(y)
    s = np.sqrt(noise.absolute ** 2 + (noise.relative * scale) ** 2)
    if np.any(s <= 0):
        return None
    return s


# ----------------------------------------------------------------------------- reading
def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    from drape_fenicsx.calibration.csvfile import read_table

    return read_table(path)


def _column(path, header, rows, name, key, numeric=True):
    from drape_fenicsx.calibration.csvfile import column

    return column(path, header, rows, name, key, numeric)


def read_sidecar(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CaseError(str(path), "file", "sidecar not found", "an existing TOML file")
    from drape_fenicsx.case.base import read_text

    try:
        data = tomllib.loads(read_text(path, "toml", "a UTF-8 TOML sidecar"))
    except tomllib.TOMLDecodeError as err:
        raise CaseError(str(path), "toml", f"not valid TOML: {err}") from None
    if data.get("format") != FORMAT:
        raise CaseError(str(path), "format", f"not a recording sidecar (got {data.get('format')!r})", f"'{FORMAT}'")
    if data.get("version") != VERSION:
        raise CaseError(str(path), "version", f"unsupported version {data.get('version')!r}", str(VERSION))
    kind = data.get("kind")
    if kind not in ("curves", "field"):
        raise CaseError(str(path), "kind", f"unknown kind {kind!r}", "curves, field")
    return data


def load_recording(sidecar) -> list[Observation]:
    """Observations of one sidecar (+ CSV with the same stem)."""
    sidecar = Path(sidecar)
    data = read_sidecar(sidecar)
    file = str(sidecar)
    csv_path = sidecar.with_suffix(".csv")
    header, rows = _read_csv(csv_path)
    if data["kind"] == "curves":
        spec = _validate(CurvesSidecar, data, "", file)
        x = _column(csv_path, header, rows, spec.x, "x")
        y = _column(csv_path, header, rows, spec.y, "y")
        ids = _column(csv_path, header, rows, spec.curve, "curve", numeric=False)
        sig = _column(csv_path, header, rows, spec.sigma, "sigma") if spec.sigma else None
        if sig is not None and np.any(sig <= 0):
            raise CaseError(str(csv_path), "sigma", "noise levels must be > 0", "> 0")
        seq = _column(csv_path, header, rows, spec.order, "order") if spec.order else None  # finite numbers
        out = []
        for i, c in enumerate(spec.curves):
            _check_conditions(file, spec.test, f"curves[{i}]", c.conditions)
            m = ids == c.id
            if not m.any():
                raise CaseError(file, f"curves[{i}].id", f"curve {c.id!r} has no rows in {csv_path.name}",
                                ", ".join(sorted(set(ids))))
            order = np.argsort(x[m], kind="stable")
            xs, ys = x[m][order], y[m][order]
            s = sig[m][order] if sig is not None else noise_sigma(ys, spec.noise)
            out.append(Observation(f"{sidecar.stem}:{c.id}", xs, ys, s, dict(c.conditions), "curve", spec.y,
                                   spec.test, f"{spec.x}", f"{spec.y}", None, "reference", c.held_out, file,
                                   f"curves[{i}]", None if seq is None else seq[m][order]))
        unknown = sorted(set(ids) - {c.id for c in spec.curves})
        if unknown:
            raise CaseError(file, "curves", f"curve ids {unknown} in the CSV have no [[curves]] table",
                            "one [[curves]] table per curve id")
        return out
    spec = _validate(FieldSidecar, data, "", file)
    _check_conditions(file, spec.test, "conditions", spec.conditions)
    cols = spec.columns
    for need in cols[:3]:
        if need not in header:
            raise CaseError(str(csv_path), "columns", f"column {need!r} not in the CSV header", ", ".join(header))
    P = np.column_stack([_column(csv_path, header, rows, c, "columns") for c in cols[:3]])
    if spec.quantity in ("scan", "wrinkle"):
        vals = np.zeros(len(P))
    else:
        if len(cols) < 4:
            raise CaseError(file, "columns", f"a {spec.quantity} field needs a value column",
                            "x_mm, y_mm, z_mm, value")
        vals = _column(csv_path, header, rows, cols[3], "columns")
    s = noise_sigma(vals, spec.noise, field_scale=True) if spec.quantity not in ("scan", "wrinkle") else None
    return [Observation(f"{sidecar.stem}", np.arange(len(P), dtype=float), vals, s, dict(spec.conditions), "field",
                        spec.quantity, spec.test, "point", f"{spec.quantity} [{spec.units.value}]", P, spec.frame,
                        spec.held_out, file, "")]


def load_recordings(directory, test: str | None = None) -> list[Observation]:
    """All recordings (``*.toml`` sidecars) of a folder, sorted by file name."""
    d = Path(directory)
    if not d.is_dir():
        raise CaseError(str(d), "recordings", "recordings folder not found", "an existing directory")
    out = []
    for p in sorted(d.glob("*.toml")):
        obs = load_recording(p)
        out += [o for o in obs if test is None or o.test == test]
    if not out:
        raise CaseError(str(d), "recordings", "no recordings found" + (f" for test {test!r}" if test else ""),
                        "*.toml sidecars of format 'drape-recording' with matching CSV files")
    return out


# ----------------------------------------------------------------------------- conditions
@dataclass(frozen=True)
class ConditionSpec:
    """A test condition a forward model reads from the recordings' ``conditions``."""

    unit: str
    what: str
    lower: float = -math.inf
    upper: float = math.inf
    required: bool = False


def check_conditions(observations, accepted: dict, test: str) -> None:
    """CaseError (sidecar, key, allowed names/range) for unknown, missing or out-of-range conditions."""
    names = ", ".join(f"{k} ({v.what}, {v.unit})" for k, v in accepted.items())
    for o in observations:
        where = f"{o.entry}.conditions" if o.entry else "conditions"
        for k, v in o.conditions.items():
            if k not in accepted:
                raise CaseError(o.source or o.name, f"{where}.{k}", f"unknown condition {k!r} for a {test} recording",
                                names)
            c = accepted[k]
            if not (c.lower <= v <= c.upper):
                raise CaseError(o.source or o.name, f"{where}.{k}", f"{v:g} {c.unit} is out of range",
                                f"{c.lower:g} .. {c.upper:g} {c.unit}")
        for k, c in accepted.items():
            if c.required and k not in o.conditions:
                raise CaseError(o.source or o.name, f"{where}.{k}", f"missing condition {k!r} ({c.what})",
                                f"{k} = <number in {c.unit}> in the conditions of every {test} recording")


# ----------------------------------------------------------------------------- writing
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def write_curves(path, observations: list[Observation], *, test: str, x: str, y: str, units=("", ""),
                 noise: dict | None = None, write_sigma: bool = False) -> Path:
    """Write curve observations as ``path.csv`` + ``path.toml`` (ids: text after ':' in the name)."""
    path = Path(path).with_suffix("")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_order = all(o.order is not None for o in observations)   # the measurement order, when known
    with open(path.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["curve", x, y] + (["sigma"] if write_sigma else []) + (["order"] if write_order else []))
        for o in observations:
            cid = o.name.split(":")[-1]
            for i in range(o.size):
                w.writerow([cid, repr(float(o.x[i])), repr(float(o.y[i]))]
                           + ([repr(float(o.sigma[i]))] if write_sigma else [])
                           + ([repr(float(o.order[i]))] if write_order else []))
    lines = [f'format = "{FORMAT}"', f"version = {VERSION}", 'kind = "curves"', f"test = {_toml_value(test)}",
             f"x = {_toml_value(x)}", f"y = {_toml_value(y)}", 'curve = "curve"']
    if write_sigma:
        lines.append('sigma = "sigma"')
    if write_order:
        lines.append('order = "order"')
    lines += ["[units]", f"x = {_toml_value(units[0])}", f"y = {_toml_value(units[1])}"]
    if noise is not None and not write_sigma:
        lines += ["[noise]"] + [f"{k} = {_toml_value(float(v))}" for k, v in noise.items()]
    for o in observations:
        lines += ["[[curves]]", f"id = {_toml_value(o.name.split(':')[-1])}", f"held_out = {_toml_value(o.held_out)}",
                  f"conditions = {_toml_value({k: float(v) for k, v in o.conditions.items()})}"]
    path.with_suffix(".toml").write_text("\n".join(lines) + "\n")
    return path.with_suffix(".toml")


def write_field(path, obs: Observation, *, noise: dict | None = None, unit: str = "") -> Path:
    path = Path(path).with_suffix("")
    path.parent.mkdir(parents=True, exist_ok=True)
    has_value = obs.quantity not in ("scan", "wrinkle")
    cols = ["x_mm", "y_mm", "z_mm"] + (["value"] if has_value else [])
    with open(path.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(obs.size):
            w.writerow([repr(float(v)) for v in obs.coords[i]] + ([repr(float(obs.y[i]))] if has_value else []))
    lines = [f'format = "{FORMAT}"', f"version = {VERSION}", 'kind = "field"', f"test = {_toml_value(obs.test or 'forming')}",
             f"quantity = {_toml_value(obs.quantity)}", f"frame = {_toml_value(obs.frame)}",
             f"columns = {_toml_value(cols)}", f"held_out = {_toml_value(obs.held_out)}",
             f"conditions = {_toml_value({k: float(v) for k, v in obs.conditions.items()})}",
             "[units]", f"value = {_toml_value(unit)}"]
    if noise is not None:
        lines += ["[noise]"] + [f"{k} = {_toml_value(float(v))}" for k, v in noise.items()]
    path.with_suffix(".toml").write_text("\n".join(lines) + "\n")
    return path.with_suffix(".toml")


# ----------------------------------------------------------------------------- mapping
def densify_surface(points, triangles, n: int = 3) -> np.ndarray:
    """Points of a triangulated surface at barycentric sub-grid positions (n per edge)."""
    P = np.asarray(points, float)
    T = np.asarray(triangles, int)
    bary = [(i / n, j / n, 1 - (i + j) / n) for i in range(n + 1) for j in range(n + 1 - i)]
    B = np.array(bary)
    out = np.einsum("bk,tkd->tbd", B, P[T]).reshape(-1, 3)
    return np.unique(np.round(out, 9), axis=0)


@dataclass
class Registration:
    offset_mm: np.ndarray
    rms_before_mm: float
    rms_after_mm: float
    points: int

    def to_dict(self) -> dict:
        return {"offset_mm": [float(v) for v in self.offset_mm], "rms_distance_before_mm": self.rms_before_mm,
                "rms_distance_after_mm": self.rms_after_mm, "scan_points": self.points,
                "method": "rigid translation by point-to-plane ICP (PCA normals of the densified simulated "
                          "surface, 90 % trimmed pairs, scipy cKDTree)"}


def register(scan_points, surface_points, *, iterations: int = 50, trim: float = 0.9, neighbours: int = 12,
             tol_mm: float = 1e-6) -> Registration:
    """Rigid translation t such that scan - t lies on the simulated surface.

    Point-to-plane ICP for a translation: surface normals from the PCA of the ``neighbours``
    nearest surface points; each iteration solves min_t sum ((q_i - t - p_i) . n_i)^2 over the
    ``trim`` fraction of the closest pairs (robust to outliers and to scan points beyond the
    simulated blank). The simulated surface is a dense point cloud (``densify_surface``).
    Returns the offset of the recording relative to the simulation (recorded = simulated + t).
    """
    from scipy.spatial import cKDTree

    S = np.asarray(scan_points, float)
    P = np.asarray(surface_points, float)
    tree = cKDTree(P)
    _, nb = tree.query(P, min(neighbours, len(P)))
    C = P[nb] - P[nb].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", C, C))
    normals = vec[:, :, 0]
    d0, _ = tree.query(S)
    t = np.zeros(3)
    for _ in range(iterations):
        q = S - t
        _, idx = tree.query(q)
        n = normals[idx]
        r = np.einsum("ij,ij->i", q - P[idx], n)
        keep = np.abs(r) <= np.quantile(np.abs(r), trim)
        dt = np.linalg.lstsq(n[keep], r[keep], rcond=None)[0]
        t = t + dt
        if np.linalg.norm(dt) < tol_mm:
            break
    d1, _ = tree.query(S - t)
    return Registration(t, float(math.sqrt(np.mean(d0 ** 2))), float(math.sqrt(np.mean(d1 ** 2))), len(S))


def nearest_values(query_points, sim_points, sim_values, offset=None) -> np.ndarray:
    """Simulated values at the nodes nearest to the (registered) recorded points."""
    from scipy.spatial import cKDTree

    Q = np.asarray(query_points, float)
    if offset is not None:
        Q = Q - np.asarray(offset, float)
    _, idx = cKDTree(np.asarray(sim_points, float)).query(Q)
    return np.asarray(sim_values)[idx]
