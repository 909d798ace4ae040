"""``drape calibrate test.toml [--data curve.csv]``: a calibration described by a TOML file.

The test file names the virtual test, the base material (a ``[materials.<name>]`` table with
the keys of forming case files), the law to fit and how to read the CSV. Paths in it are
relative to the test file. Example (``demos/calibration_twintex_bias.toml``)::

    name = "twintex_bias_extension"
    [test]
    type = "bias_extension"        # bias_extension | picture_frame | moment_curvature
    material = "twintex"
    width_mm = 150.0
    height_mm = 450.0
    element_size_mm = 15.0
    [data]
    file = "data/twintex_bias_150x450.csv"   # or --data on the command line
    x_column = "displacement_mm"   # CSV header names
    y_column = "force_N"
    source = "Cao et al. (2008), Fig. 38"
    [fit]
    law = "shear_table"            # shear_table | shear_polynomial | softening_bending
    angles_deg = [5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 56.0]
    force_offset = true            # fit a constant force (preload / tare)
    slip = true                    # fit the clamp slip compliance (characterisation.specimen_slip)
    [materials.twintex]            # the base card: tension etc. are kept, the shear law is fitted
    type = "woven"
    ...

How the FE fit is done (``[fit] method``): ``fe_refine`` (default) fits the closed-form
pin-joint model first, then corrects it with a few FE runs (``calibration.fe_refine``:
defect correction; the uncertainties come from an FE Jacobian at the optimum whose columns
are shared among the MPI ranks); ``least_squares`` runs the FE test inside the optimiser
(several FE runs per iteration: slower, kept for comparison).

Outputs (in ``--output``, default results/calibration/<name> in the working directory):
``card.toml`` (the fitted material card and, in ``[characterisation.<name>]``, the force
offset, the slip compliance, the specimen and the range the data covered), ``report.json``
(parameters, uncertainties, correlations, fit statistics, FE runs, sources), ``fit.png``,
``correlation.png`` and ``law.png``. Progress (one line per FE run or model evaluation:
cost and best cost) goes to standard output.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal

import numpy as np
from mpi4py import MPI
from pydantic import Field, model_validator

from drape_fenicsx.case import MATERIAL_SPECS, Strict, _validate, read_toml
from drape_fenicsx.errors import CaseError


class TestSpec(Strict):
    type: Literal["bias_extension", "picture_frame", "moment_curvature"] = Field(
        description="bias_extension, picture_frame, moment_curvature")
    material: str | None = Field(None, description="name of a [materials.<name>] table (the base card)")
    width_mm: float | None = Field(None, gt=0, description="> 0 mm (bias extension)")
    height_mm: float | None = Field(None, gt=0, description="> width_mm (bias extension)")
    side_mm: float | None = Field(None, gt=0, description="> 0 mm (picture frame)")
    misalignment_deg: float = Field(0.0, ge=-45, le=45, description="-45 .. 45 deg")
    element_size_mm: float = Field(10.0, gt=0, description="> 0 mm")
    increments: int | None = Field(16, ge=1, le=1000,
                                   description="1..1000 load increments uniform in the shear angle "
                                               "(none: one per measured point)")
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
    file: str | None = Field(None, description="CSV file relative to this file (--data overrides it)")
    x_column: str = Field(description="a CSV header name")
    y_column: str = Field(description="a CSV header name")
    x_factor: float = Field(1.0, gt=0, description="> 0: multiplies x into mm (or 1/mm)")
    y_factor: float = Field(1.0, gt=0, description="> 0: multiplies y into N (or N mm/mm)")
    x_min: float | None = None
    x_max: float | None = None
    noise_relative: float | None = Field(None, gt=0, description="> 0 (sigma_i = relative * |y_i|)")
    noise_absolute: float = Field(0.0, ge=0, description=">= 0 in y units")
    noise: Literal["given", "residuals"] | None = Field(None, description="given, residuals")
    source: str = ""


class FitSpec(Strict):
    law: Literal["shear_table", "shear_polynomial", "softening_bending"] = Field(
        description="shear_table, shear_polynomial, softening_bending")
    angles_deg: list[float] | None = None
    initial_N_per_mm: list[float] | None = None
    monotone: bool = True
    exponents: list[int] | None = None
    force_offset: bool = Field(False, description="fit a constant force (bias extension)")
    slip: bool = Field(False, description="fit the clamp slip compliance (bias extension)")
    slip_initial_mm2_per_N: float = Field(10.0, ge=0, description=">= 0 mm^2/N")
    D0_Nmm: float = Field(100.0, gt=0)
    D_inf_Nmm: float = Field(5.0, gt=0)
    kappa_c_per_mm: float = Field(2e-3, gt=0)
    sharpness: float = Field(4.0, gt=0)
    method: Literal["fe_refine", "least_squares"] = Field("fe_refine", description="fe_refine, least_squares")
    tolerance_std: float = Field(0.1, gt=0, le=10, description="0 < tol <= 10 standard uncertainties")
    max_fe_runs: int = Field(8, ge=1, le=100, description="1 .. 100 (fe_refine)")
    max_evaluations: int = Field(60, ge=2, le=10000, description="2 .. 10000 (least_squares)")
    prefit: bool = Field(True, description="start the FE fit from the closed-form (ideal kinematics) fit")
    rel_step: float = Field(1e-3, gt=0, lt=0.1, description="finite-difference step relative to each parameter scale")


class SpecimenSpec(Strict):
    """A further bias-extension specimen of the same fabric, fitted with the same law and slip."""
    width_mm: float = Field(gt=0, description="> 0 mm")
    height_mm: float = Field(gt=0, description="> width_mm")
    file: str = Field(min_length=1, description="CSV file relative to this file (same columns as [data])")
    source: str = ""

    @model_validator(mode="after")
    def _check(self):
        if self.height_mm <= self.width_mm:
            raise ValueError("height_mm must be > width_mm")
        return self


class CalibrationSpec(Strict):
    name: str = Field("calibration", min_length=1)
    units: Literal["mm-N-s-MPa-degC"] = "mm-N-s-MPa-degC"
    test: TestSpec
    data: DataSpec
    fit: FitSpec
    specimens: list[SpecimenSpec] = Field([], description="[[specimens]] tables: further bias-extension sizes")
    materials: dict[str, dict] = {}


def load_spec(path):
    file, raw = read_toml(path)
    spec = _validate(CalibrationSpec, raw, "", file)
    materials = {}
    import drape_fenicsx.bending_laws  # noqa: F401  (registers the nonlinear bending card type)

    for name, m in spec.materials.items():
        kind = m.get("type") if isinstance(m, dict) else None
        ms = MATERIAL_SPECS.get(kind)
        if ms is None:
            raise CaseError(file, f"materials.{name}.type", f"unknown material type {kind!r}",
                            ", ".join(MATERIAL_SPECS))
        materials[name] = _validate(ms, m, f"materials.{name}", file)
    if spec.test.material is not None and spec.test.material not in materials:
        raise CaseError(file, "test.material", f"no [materials.{spec.test.material}] table",
                        ", ".join(materials) or "a name defined under [materials]")
    shear_laws = ("shear_table", "shear_polynomial")
    if spec.test.type == "moment_curvature" and spec.fit.law != "softening_bending":
        raise CaseError(file, "fit.law", "a moment-curvature curve calibrates a bending law", "softening_bending")
    if spec.test.type != "moment_curvature" and spec.fit.law not in shear_laws:
        raise CaseError(file, "fit.law", f"a {spec.test.type} test calibrates a shear law", ", ".join(shear_laws))
    if spec.fit.law == "shear_table" and not spec.fit.angles_deg:
        raise CaseError(file, "fit.angles_deg", "a shear table needs its knot angles", "angles > 0 deg")
    for key in ("force_offset", "slip"):
        if getattr(spec.fit, key) and spec.test.type != "bias_extension":
            raise CaseError(file, f"fit.{key}", "only the bias-extension test has this term", "false")
    if spec.specimens and spec.test.type != "bias_extension":
        raise CaseError(file, "specimens", "further specimen sizes are for bias-extension tests", "no [[specimens]]")
    return spec, materials


def _relative(test_path, name) -> Path:
    p = Path(name)
    return p if p.is_absolute() else Path(test_path).resolve().parent / p


def data_path(spec, test_path, cli_data=None) -> Path:
    """The CSV: ``--data`` (relative to the working directory) or ``[data] file`` (relative to the test file)."""
    if cli_data is not None:
        return Path(cli_data)
    if spec.data.file is None:
        raise CaseError(str(test_path), "data.file", "no data file: give [data] file or --data",
                        "a CSV path relative to the test file")
    return _relative(test_path, spec.data.file)


def specimen_curves(spec, test_path, cli_data=None) -> list[dict]:
    """Every curve of the calibration: the [test] specimen, then each [[specimens]] entry."""
    t = spec.test
    first = data_path(spec, test_path, cli_data)
    x, y = read_curve(first, spec.data)
    curves = [{"file": first, "x": x, "y": y, "W": t.width_mm, "H": t.height_mm, "source": spec.data.source}]
    for s in spec.specimens:
        f = _relative(test_path, s.file)
        x, y = read_curve(f, spec.data)
        curves.append({"file": f, "x": x, "y": y, "W": s.width_mm, "H": s.height_mm,
                       "source": s.source or spec.data.source})
    for c in curves:
        _check_range(spec, c["x"], str(c["file"]), c["W"], c["H"])
    return curves


def read_curve(csv_path, data: DataSpec):
    """(x, y) columns of a CSV with a header line, scaled, cropped and sorted by x."""
    from drape_fenicsx.calibration.csvfile import column, read_table

    csv_path = Path(csv_path)
    header, rows = read_table(csv_path)
    x = column(csv_path, header, rows, data.x_column, "data.x_column") * data.x_factor
    y = column(csv_path, header, rows, data.y_column, "data.y_column") * data.y_factor
    keep = np.isfinite(x) & np.isfinite(y)
    if data.x_min is not None:
        keep &= x >= data.x_min
    if data.x_max is not None:
        keep &= x <= data.x_max
    x, y = x[keep], y[keep]
    if x.size < 3:
        raise CaseError(str(csv_path), data.y_column, f"only {x.size} usable rows", "at least 3 numeric rows")
    o = np.argsort(x)
    x, y = x[o], y[o]
    if np.any(np.diff(x) <= 0):
        raise CaseError(str(csv_path), data.x_column, "x values must be distinct", "one y per x")
    return x, y


def _check_range(spec, x, file, W=None, H=None):
    from drape_fenicsx.characterisation.bias_extension import locking_displacement

    t = spec.test
    if t.type == "bias_extension" and x.max() >= locking_displacement(W, H):
        raise CaseError(file, "test.height_mm",
                        f"the data reach {x.max():.1f} mm, beyond the displacement at which zone A of a "
                        f"{W:g} x {H:g} mm specimen closes completely",
                        f"displacements < {locking_displacement(W, H):.1f} mm (check the size)")
    if t.type == "picture_frame" and x.max() >= (2.0 - 2.0 ** 0.5) * t.side_mm:
        raise CaseError(file, "test.side_mm", f"the data reach {x.max():.1f} mm, beyond a closed frame",
                        f"displacements < {(2.0 - 2.0 ** 0.5) * t.side_mm:.1f} mm")
    if np.any(x < 0):
        raise CaseError(file, spec.data.x_column, "negative abscissae", ">= 0")


def build_problem(spec, materials, curves, comm=MPI.COMM_WORLD, progress=None):
    """(problem, law parametrisation, FE/law model, closed-form model or None, base material)."""
    from drape_fenicsx.calibration.core import CalibrationProblem, Dataset, relative_noise
    from drape_fenicsx.calibration.laws import ShearPolynomial, ShearTable, SofteningBendingLaw
    from drape_fenicsx.calibration.models import (BiasExtensionModel, MomentCurvatureModel, PictureFrameModel,
                                                  SpecimenSet)

    t, f, dspec = spec.test, spec.fit, spec.data
    base = materials[t.material].build(t.material) if t.material else None

    def sigma(y):
        if dspec.noise_relative:
            return relative_noise(y, dspec.noise_relative, dspec.noise_absolute)
        return dspec.noise_absolute if dspec.noise_absolute > 0 else None

    ideal = None
    x = curves[0]["x"]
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
            law = ShearPolynomial(f.exponents or [1, 3, 5], f.initial_N_per_mm,
                                  locking_angle_deg=lock.locking_angle_deg, locking_stiffness=lock.locking_stiffness)
        if t.type == "bias_extension":
            model = SpecimenSet([BiasExtensionModel(base, law, c["W"], c["H"], c["x"],
                                                    element_size_mm=t.element_size_mm, increments=t.increments,
                                                    force_offset=f.force_offset, thickness_mm=t.thickness_mm,
                                                    comm=comm, slip=f.slip, slip_initial=f.slip_initial_mm2_per_N)
                                 for c in curves])
        else:
            model = PictureFrameModel(base, law, t.side_mm, x, element_size_mm=t.element_size_mm,
                                      increments=t.increments or 10, misalignment_deg=t.misalignment_deg,
                                      comm=comm)
        ideal = model.ideal()
        labels = ("crosshead displacement (mm)", "force (N)")
    names = [spec.name] if len(curves) == 1 else [f"{spec.name} {c['W']:g} x {c['H']:g} mm" for c in curves]
    ds = [Dataset(n, c["x"], c["y"], sigma=sigma(c["y"]), x_label=labels[0], y_label=labels[1], source=c["source"])
          for n, c in zip(names, curves)]
    problem = CalibrationProblem(model.parameters, ds, model, rel_step=f.rel_step, progress=progress)
    return problem, law, model, ideal, base


def _say(comm):
    def say(msg):
        if comm.rank == 0:
            print(msg, flush=True)
    return say


def _progress_printer(say, label):
    t0 = time.perf_counter()

    def progress(n, cost, best):
        say(f"calibrate: {label} {n}: cost {cost:.5g} (best {best:.5g}), {time.perf_counter() - t0:.1f} s")
    return progress


def fit(spec, problem, model, ideal, comm, say):
    """The fit of a built problem: closed-form start, then FE refinement or FE least squares."""
    from drape_fenicsx.calibration.core import CalibrationProblem, calibrate
    from drape_fenicsx.calibration.fe_refine import fe_refine

    noise = spec.data.noise
    if ideal is None:  # the law is the model (moment-curvature): a direct fit
        problem.progress = _progress_printer(say, "evaluation")
        return calibrate(problem, noise=noise, max_nfev=max(spec.fit.max_evaluations, 200))
    x0 = None
    if spec.fit.prefit or spec.fit.method == "fe_refine":
        t0 = time.perf_counter()
        pre = calibrate(CalibrationProblem(problem.parameters, problem.datasets, ideal, rel_step=1e-4),
                        noise=noise or ("given" if problem.has_noise else "residuals"), max_nfev=400)
        x0 = pre.values
        say(f"calibrate: closed-form fit: cost {0.5 * pre.chi2:.5g}, {pre.optimizer['model_evaluations']} "
            f"evaluations ({time.perf_counter() - t0:.2f} s)")
    if spec.fit.method == "fe_refine":
        return fe_refine(problem, ideal, x0, noise=noise or ("given" if problem.has_noise else "residuals"),
                         tol=spec.fit.tolerance_std, max_fe_runs=spec.fit.max_fe_runs, comm=comm, log=say,
                         free_columns=getattr(model, "fe_free_columns", ()))
    problem.progress = _progress_printer(say, "FE run")
    return calibrate(problem, noise=noise, max_nfev=spec.fit.max_evaluations, x0=x0)


def calibrate_file(test_path, data=None, output_dir=None, comm=MPI.COMM_WORLD, progress: bool = True) -> dict:
    """Run the calibration of a test file against a CSV; write card, report and plots."""
    from drape_fenicsx.calibration.card import card_from_woven, card_text, validate_card
    from drape_fenicsx.calibration.report import plot_correlation, plot_fit, plot_shear_law, write_json

    t0 = time.perf_counter()
    say = _say(comm) if progress else (lambda m: None)
    spec, materials = load_spec(test_path)
    curves = specimen_curves(spec, test_path, data)
    csv_path, x, y = curves[0]["file"], curves[0]["x"], curves[0]["y"]
    problem, law, model, ideal, base = build_problem(spec, materials, curves, comm)
    say(f"calibrate: {spec.name}: {spec.test.type}, {len(problem.parameters)} parameters, "
        f"{sum(c['x'].size for c in curves)} points from {', '.join(c['file'].name for c in curves)}; "
        f"method {spec.fit.method if ideal is not None else 'direct fit of the law'}")
    result = fit(spec, problem, model, ideal, comm, say)
    out = Path(output_dir or Path("results") / "calibration" / spec.name)
    k = len(law.parameters)
    name = spec.test.material or spec.name
    st = result.dataset_stats[0]
    comments = [f"fitted by drape calibrate ({spec.name}) to {csv_path.name}",
                f"source: {spec.data.source}" if spec.data.source else "source: (not given)",
                f"R^2 = {st['r2']:.5f}, RMS = {st['rms']:.4g}; all uncertainties in report.json"]
    terms = None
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
        terms = {"test": "moment_curvature", "data_file": csv_path.name, "source": spec.data.source,
                 "r2": st["r2"], "rms": st["rms"]}
    else:
        card = card_from_woven(base, shear_card=law.card(result.values[:k]))
        terms = card_test_terms(spec, result, curves)
    warnings = weak_parameters(result)
    for w in warnings:
        say(f"calibrate: warning: {w}")
        comments.append(f"warning: {w}")
    text = card_text(name, card, comments, terms)
    validate_card(text)  # the card must load through the case-file schema
    report = {"name": spec.name, "test": spec.test.model_dump(), "data": {"files": [str(c["file"]) for c in curves],
              **spec.data.model_dump(), "points": [int(c["x"].size) for c in curves]}, "fit": spec.fit.model_dump(),
              "specimens": [[c["W"], c["H"]] for c in curves] if spec.test.type == "bias_extension" else None,
              "result": result.to_dict(), "warnings": warnings, "card_file": "card.toml",
              "wall_time_s": time.perf_counter() - t0}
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
            plot_shear_law(law, result, out / "law.png", max(_max_shear_deg(spec, c) for c in curves))
    comm.barrier()
    say(f"calibrate: done in {time.perf_counter() - t0:.1f} s")
    return {"output": str(out), "result": result, "report": report}


def card_test_terms(spec, result, curves) -> dict:
    """[characterisation.<name>] of the card: the test terms the fit found and where it is valid."""
    t = spec.test
    names = list(result.names)
    terms = {"test": t.type, "thickness_mm": t.thickness_mm,
             "data_file": ", ".join(Path(c["file"]).name for c in curves),
             "source": "; ".join(dict.fromkeys(c["source"] for c in curves if c["source"])),
             "shear_angle_range_deg": [0.0, round(max(_max_shear_deg(spec, c) for c in curves), 2)],
             "r2": float(min(st["r2"] for st in result.dataset_stats)),
             "rms": float(np.sqrt(np.mean([st["rms"] ** 2 for st in result.dataset_stats])))}
    terms["specimens_mm"] = [[c["W"], c["H"]] for c in curves] if t.type == "bias_extension" else [[t.side_mm]]
    offsets = [j for j, n in enumerate(names) if n.startswith("force_offset")]
    if offsets:
        terms["force_offsets_N"] = [float(result.values[j]) for j in offsets]
        terms["force_offset_N"] = float(np.mean(terms["force_offsets_N"]))
        std = [float(result.std[j]) for j in offsets]
        if all(np.isfinite(std)):
            terms["force_offset_std_N"] = float(np.sqrt(np.mean(np.square(std))))
    if "slip_compliance" in names:
        j = names.index("slip_compliance")
        terms["slip_compliance_mm2_per_N"] = float(result.values[j])
        if np.isfinite(result.std[j]):
            terms["slip_compliance_std_mm2_per_N"] = float(result.std[j])
    return terms


def weak_parameters(result) -> list[str]:
    """Parameters the data do not pin down: at a bound, or with an uncertainty larger than the value."""
    out = []
    for row in result.parameter_table():
        name, v, s = row["name"], row["value"], row["std"]
        if row["at_bound"] and not (name.startswith("dtau_") and v == 0.0):
            out.append(f"{name} = {v:.4g} {row['unit']} is at its bound")
        elif not np.isfinite(s) or s > abs(v) > 0:
            what = "not identifiable from these data" if not np.isfinite(s) else f"uncertain (std {s:.3g})"
            hint = (" - the slip compliance needs curves of two specimen sizes ([[specimens]]) or a fixed value"
                    if name == "slip_compliance" else "")
            out.append(f"{name} = {v:.4g} {row['unit']} is {what}{hint}")
    return out


def _max_shear_deg(spec, curve) -> float:
    from drape_fenicsx.characterisation.bias_extension import ideal_shear_angle
    from drape_fenicsx.characterisation.picture_frame import frame_shear_angle

    t, x = spec.test, curve["x"]
    if t.type == "bias_extension":
        return float(np.degrees(ideal_shear_angle(x.max(), curve["W"], curve["H"])))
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
