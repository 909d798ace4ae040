"""``drape calibrate test.toml --data curve.csv``: a calibration described by a TOML file.

The test file names the virtual test, the base material (a ``[materials.<name>]`` table with
the keys of forming case files), the law to fit and how to read the CSV. Example::

    name = "twintex_bias_extension"
    [test]
    type = "bias_extension"        # bias_extension | picture_frame | moment_curvature
    material = "twintex"
    width_mm = 150.0
    height_mm = 450.0
    element_size_mm = 10.0
    [data]
    x_column = "displacement_mm"   # CSV header names
    y_column = "force_N"
    source = "Cao et al. (2008), Fig. 38"
    [fit]
    law = "shear_table"            # shear_table | shear_polynomial | softening_bending
    angles_deg = [5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    initial_N_per_mm = [0.005, 0.008, 0.012, 0.02, 0.04, 0.08, 0.15]
    force_offset = true
    [materials.twintex]            # the base card: tension etc. are kept, the shear law is fitted
    type = "woven"
    ...

Outputs (in ``--output``, default results/calibration/<name>): ``card.toml`` (the fitted
material card), ``report.json`` (parameters, uncertainties, correlations, fit statistics,
sources), ``fit.png``, ``correlation.png`` and ``law.png``.
"""

from __future__ import annotations

import time
import tomllib
from pathlib import Path
from typing import Literal

import numpy as np
from mpi4py import MPI
from pydantic import Field, model_validator

from drape_fenicsx.case import MATERIAL_SPECS, Strict, _validate
from drape_fenicsx.case.base import read_text
from drape_fenicsx.errors import CaseError


class TestSpec(Strict):
    type: Literal["bias_extension", "picture_frame", "moment_curvature"]
    material: str | None = Field(None, description="name of a [materials.<name>] table (the base card)")
    width_mm: float | None = Field(None, gt=0, description="> 0 mm (bias extension)")
    height_mm: float | None = Field(None, gt=0, description="> width_mm (bias extension)")
    side_mm: float | None = Field(None, gt=0, description="> 0 mm (picture frame)")
    misalignment_deg: float = 0.0
    element_size_mm: float = Field(10.0, gt=0, description="> 0 mm")
    increments: int | None = Field(None, ge=1, le=1000,
                                   description="1..1000 load increments; default: one per measured point")
    thickness_mm: float = Field(1.0, gt=0, description="> 0 mm")

    @model_validator(mode="after")
    def _check(self):
        if self.type == "bias_extension" and (self.width_mm is None or self.height_mm is None
                                              or self.height_mm <= self.width_mm):
            raise ValueError("a bias-extension test needs width_mm and height_mm > width_mm")
        if self.type == "picture_frame" and self.side_mm is None:
            raise ValueError("a picture-frame test needs side_mm")
        if self.type != "moment_curvature" and self.material is None:
            raise ValueError("an FE test needs the base material (test.material)")
        return self


class DataSpec(Strict):
    x_column: str
    y_column: str
    x_factor: float = Field(1.0, gt=0, description="> 0: multiplies x into mm (or 1/mm)")
    y_factor: float = Field(1.0, gt=0, description="> 0: multiplies y into N (or N mm/mm)")
    x_min: float | None = None
    x_max: float | None = None
    noise_relative: float | None = Field(None, gt=0, description="> 0 (sigma_i = relative * |y_i|)")
    noise_absolute: float = Field(0.0, ge=0, description=">= 0 in y units")
    noise: Literal["given", "residuals"] | None = None
    source: str = ""


class FitSpec(Strict):
    law: Literal["shear_table", "shear_polynomial", "softening_bending"]
    angles_deg: list[float] | None = None
    initial_N_per_mm: list[float] | None = None
    monotone: bool = True
    exponents: list[int] | None = None
    force_offset: bool = False
    D0_Nmm: float = Field(100.0, gt=0)
    D_inf_Nmm: float = Field(5.0, gt=0)
    kappa_c_per_mm: float = Field(2e-3, gt=0)
    sharpness: float = Field(4.0, gt=0)
    max_evaluations: int = Field(60, ge=2, le=10000)
    prefit: bool = Field(True, description="start the FE fit from the closed-form (ideal kinematics) fit")
    rel_step: float = Field(1e-3, gt=0, lt=0.1, description="finite-difference step relative to each parameter scale")


class CalibrationSpec(Strict):
    name: str = Field("calibration", min_length=1)
    units: Literal["mm-N-s-MPa-degC"] = "mm-N-s-MPa-degC"
    test: TestSpec
    data: DataSpec
    fit: FitSpec
    materials: dict[str, dict] = {}


def load_spec(path):
    path = Path(path)
    if not path.is_file():
        raise CaseError(str(path), "file", "calibration file not found", "an existing TOML file")
    try:
        raw = tomllib.loads(read_text(path, "toml", "a UTF-8 TOML file"))
    except tomllib.TOMLDecodeError as err:
        raise CaseError(str(path), "toml", f"not valid TOML: {err}") from None
    spec = _validate(CalibrationSpec, raw, "", str(path))
    materials = {}
    import drape_fenicsx.bending_laws  # noqa: F401  (registers the nonlinear bending card type)

    for name, m in spec.materials.items():
        kind = m.get("type") if isinstance(m, dict) else None
        ms = MATERIAL_SPECS.get(kind)
        if ms is None:
            raise CaseError(str(path), f"materials.{name}.type", f"unknown material type {kind!r}",
                            ", ".join(MATERIAL_SPECS))
        materials[name] = _validate(ms, m, f"materials.{name}", str(path))
    if spec.test.material is not None and spec.test.material not in materials:
        raise CaseError(str(path), "test.material", f"no [materials.{spec.test.material}] table",
                        ", ".join(materials) or "a name defined under [materials]")
    shear_laws = ("shear_table", "shear_polynomial")
    if spec.test.type == "moment_curvature" and spec.fit.law != "softening_bending":
        raise CaseError(str(path), "fit.law", "a moment-curvature curve calibrates a bending law",
                        "softening_bending")
    if spec.test.type != "moment_curvature" and spec.fit.law not in shear_laws:
        raise CaseError(str(path), "fit.law", f"a {spec.test.type} test calibrates a shear law",
                        ", ".join(shear_laws))
    if spec.fit.law == "shear_table" and not spec.fit.angles_deg:
        raise CaseError(str(path), "fit.angles_deg", "a shear table needs its knot angles", "angles > 0 deg")
    return spec, materials


def read_curve(csv_path, data: DataSpec):
    """(x, y) columns of a CSV with a header line, scaled, cropped and sorted by x."""
    csv_path = Path(csv_path)
    if not csv_path.is_file():
        raise CaseError(str(csv_path), "data", "data file not found", "an existing CSV file")
    import io

    text = read_text(csv_path, "data", "a UTF-8 CSV with a header line")  # (a byte-order mark is stripped)
    try:
        arr = np.genfromtxt(io.StringIO(text), delimiter=",", names=True)
    except ValueError as err:
        raise CaseError(str(csv_path), "data", f"not a CSV table of numbers: {err}",
                        "a header line, then rows of numbers separated by commas") from None
    names = arr.dtype.names or ()
    for key, col in (("data.x_column", data.x_column), ("data.y_column", data.y_column)):
        if col not in names:
            raise CaseError(str(csv_path), key, f"no column {col!r}", ", ".join(names))
    x = np.asarray(arr[data.x_column], float) * data.x_factor
    y = np.asarray(arr[data.y_column], float) * data.y_factor
    keep = np.isfinite(x) & np.isfinite(y)
    if data.x_min is not None:
        keep &= x >= data.x_min
    if data.x_max is not None:
        keep &= x <= data.x_max
    x, y = x[keep], y[keep]
    o = np.argsort(x)
    x, y = x[o], y[o]
    if np.any(np.diff(x) <= 0):
        raise CaseError(str(csv_path), data.x_column, "x values must be distinct", "one y per x")
    return x, y


def build_problem(spec, materials, x, y, comm=MPI.COMM_WORLD):
    """(problem, law parametrisation, model, base material) for a validated spec and curve."""
    from drape_fenicsx.calibration.core import CalibrationProblem, Dataset, relative_noise
    from drape_fenicsx.calibration.laws import ShearPolynomial, ShearTable, SofteningBendingLaw
    from drape_fenicsx.calibration.models import BiasExtensionModel, MomentCurvatureModel, PictureFrameModel

    t, f, dspec = spec.test, spec.fit, spec.data
    base = materials[t.material].build(t.material) if t.material else None
    sigma = relative_noise(y, dspec.noise_relative, dspec.noise_absolute) if dspec.noise_relative else \
        (dspec.noise_absolute if dspec.noise_absolute > 0 else None)
    if t.type == "moment_curvature":
        law = SofteningBendingLaw(f.D0_Nmm, f.D_inf_Nmm, f.kappa_c_per_mm, f.sharpness)
        model = MomentCurvatureModel(law, x)
        labels = ("curvature (1/mm)", "moment per unit width (N mm/mm)")
    else:
        lock = base.shear
        if f.law == "shear_table":
            law = ShearTable(f.angles_deg, f.initial_N_per_mm, monotone=f.monotone,
                             locking_angle_deg=lock.locking_angle_deg, locking_stiffness=lock.locking_stiffness)
        else:
            exps = f.exponents or [1, 3, 5]
            law = ShearPolynomial(exps, f.initial_N_per_mm, locking_angle_deg=lock.locking_angle_deg,
                                  locking_stiffness=lock.locking_stiffness)
        if t.type == "bias_extension":
            model = BiasExtensionModel(base, law, t.width_mm, t.height_mm, x, element_size_mm=t.element_size_mm,
                                       increments=t.increments, force_offset=f.force_offset,
                                       thickness_mm=t.thickness_mm, comm=comm)
        else:
            if f.force_offset:
                raise CaseError(None, "fit.force_offset", "only the bias-extension model has a force offset")
            model = PictureFrameModel(base, law, t.side_mm, x, element_size_mm=t.element_size_mm,
                                      increments=t.increments or 10, misalignment_deg=t.misalignment_deg,
                                      comm=comm)
        labels = ("grip displacement (mm)", "force (N)")
    ds = Dataset(spec.name, x, y, sigma=sigma, x_label=labels[0], y_label=labels[1], source=dspec.source)
    problem = CalibrationProblem(model.parameters, [ds], model, rel_step=f.rel_step)
    return problem, law, model, base


def calibrate_file(test_path, data_path, output_dir=None, comm=MPI.COMM_WORLD) -> dict:
    """Run the calibration of a test file against a CSV; write card, report and plots."""
    from drape_fenicsx.calibration.core import calibrate
    from drape_fenicsx.calibration.report import (card_from_woven, card_text, plot_correlation, plot_fit,
                                                  plot_shear_law, validate_card, write_json)

    t0 = time.perf_counter()
    spec, materials = load_spec(test_path)
    x, y = read_curve(data_path, spec.data)
    problem, law, model, base = build_problem(spec, materials, x, y, comm)
    x0 = _prefit(spec, law, problem) if spec.fit.prefit and spec.test.type != "moment_curvature" else None
    result = calibrate(problem, noise=spec.data.noise, max_nfev=spec.fit.max_evaluations, x0=x0)
    out = Path(output_dir or Path("results") / "calibration" / spec.name)
    k = len(law.parameters)
    name = spec.test.material or spec.name
    comments = [f"fitted by drape calibrate ({spec.name}) to {Path(data_path).name}",
                f"source: {spec.data.source}" if spec.data.source else "source: (not given)",
                f"R^2 = {result.dataset_stats[0]['r2']:.5f}, RMS = {result.dataset_stats[0]['rms']:.4g}; "
                "parameter uncertainties in report.json"]
    if spec.fit.law == "softening_bending":
        bend_card = {"warp": law.card(result.values), "weft": law.card(result.values)}
        if base is None:
            card = {"type": "woven_nonlinear_bending",
                    "tension_warp": {"stiffness_N_per_mm": 1000.0, "compression_factor": 0.01},
                    "tension_weft": {"stiffness_N_per_mm": 1000.0, "compression_factor": 0.01},
                    "shear": {"polynomial_N_per_mm": [0.01]}, "bending": bend_card}
            comments.append("tension and shear are placeholders (no base material given): replace them")
        else:
            card = card_from_woven(base, bending_card=bend_card, card_type="woven_nonlinear_bending")
        comments.append("the same law is written for warp and weft (one measured direction)")
    else:
        card = card_from_woven(base, shear_card=law.card(result.values[:k]))
    text = card_text(name, card, comments)
    validate_card(text)  # the card must load through the case-file schema
    report = {"name": spec.name, "test": spec.test.model_dump(), "data": {"file": str(data_path),
              **spec.data.model_dump(), "points": int(x.size)}, "fit": spec.fit.model_dump(),
              "result": result.to_dict(), "card_file": "card.toml", "wall_time_s": time.perf_counter() - t0}
    if spec.fit.law == "shear_table":
        tau, std, _ = result.propagate(lambda p: law.tau(np.asarray(p)[:k]))
        report["derived"] = {"shear_table_deg": list(map(float, law.angles_deg)), "tau_N_per_mm": tau, "tau_std": std}
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        (out / "card.toml").write_text(text)
        write_json(out / "report.json", report)
        plot_fit(problem, result, out / "fit.png", title=spec.name)
        plot_correlation(result, out / "correlation.png")
        if spec.fit.law == "softening_bending":
            _plot_moment_law(law, result, x, y, out / "law.png")
        else:
            gmax = _max_shear_deg(spec, x)
            plot_shear_law(law, result, out / "law.png", gmax)
    comm.barrier()
    return {"output": str(out), "result": result, "report": report}


def _prefit(spec, law, problem):
    """Closed-form fit with the ideal kinematics: the FE fit starts next to its optimum."""
    from drape_fenicsx.calibration.core import CalibrationProblem, calibrate
    from drape_fenicsx.calibration.models import IdealBiasExtensionModel
    from drape_fenicsx.characterisation import picture_frame as pf

    t, d = spec.test, problem.datasets[0]
    if t.type == "bias_extension":
        ideal = IdealBiasExtensionModel(law, t.width_mm, t.height_mm, d.x, force_offset=spec.fit.force_offset)
    elif t.misalignment_deg == 0.0:
        def ideal(p):
            return pf.ideal_force(d.x, law.shear_law(p).stress, t.side_mm)
    else:
        return None
    res = calibrate(CalibrationProblem(problem.parameters, [d], ideal, rel_step=1e-4), noise="residuals",
                    max_nfev=200)
    return res.values


def _max_shear_deg(spec, x) -> float:
    from drape_fenicsx.characterisation.bias_extension import ideal_shear_angle
    from drape_fenicsx.characterisation.picture_frame import frame_shear_angle

    t = spec.test
    if t.type == "bias_extension":
        return float(np.degrees(ideal_shear_angle(x.max(), t.width_mm, t.height_mm)))
    return float(np.degrees(frame_shear_angle(x.max(), t.side_mm)))


def _plot_moment_law(law, result, x, y, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kk = np.linspace(0.0, x.max() * 1.2, 300)
    M, std, _ = result.propagate(lambda p: law.moment(p, kk))
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.plot(x, y, "o", ms=3, color="0.4", label="characterised")
    ax.plot(kk, M, "C3", label="fitted softening law")
    ax.fill_between(kk, M - 1.96 * std, M + 1.96 * std, color="C3", alpha=0.25)
    ax.plot(kk, result.values[0] * kk, "k:", label="initial stiffness D0")
    ax.set_ylim(0, 1.2 * y.max())
    ax.set_xlabel("curvature (1/mm)")
    ax.set_ylabel("moment per unit width (N mm/mm)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
