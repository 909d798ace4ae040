"""``drape diagnose case.toml [--recordings DIR] [--output DIR]``: the diagnosis from a case file.

Case file (TOML; units in the key names; every path is relative to the case file)::

    [diagnosis]
    name = "friction_demo"
    test = "friction_rig"          # friction_rig | bias_extension | cantilever | forming
    recordings = "recordings_friction"   # folder of recordings (or --recordings)
    alpha = 0.05                   # false-alarm rate of the verdict (0 < alpha <= 0.2)
    max_terms = 2                  # terms added stepwise (1 .. 5)
    window_points = 6              # points per localisation window / cluster (3 .. 200)
    candidates = ["rate_friction", "adhesion"]   # optional subset (default: all the model expresses)
    consent = ["clamp_rotation"]   # terms that contradict a declared test condition, allowed anyway

    [model]                        # baseline options of the chosen test (all optional)
    # friction_rig:   mu_initial, T_ref_C, length_mm, width_mm, areal_weight_g_m2
    # bias_extension: width_mm, height_mm, exponents, initial_N_per_mm, T_ref_C, increments,
    #                 card (a calibrated card as the baseline), material, fe_correction, element_size_mm
    # cantilever:     D_initial_Nmm, T_ref_C, areal_weight_g_m2, clamp ("rigid" | "compliant")
    # forming:        case_file, element_size_mm, T_centre_C, T_edge_C, T_ref_C, mu_initial, holder_force_N,
    #                 cache_dir

    [output]
    directory = "results/diagnosis/friction_demo"

Recordings: every ``*.toml`` sidecar of the folder whose ``test`` matches (``recordings``). Their
conditions are checked against what the test accepts (``CONDITIONS`` of each forward model,
listed in ``drape_fenicsx/diagnosis/README.md``): an unknown or missing condition, a geometry
that cannot hold the recorded displacements and abscissae out of range are ``CaseError`` s
naming the file, the key and the allowed values. Writes ``verdict.json``, ``report.md``,
``report.html`` and figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from drape_fenicsx.case import Strict, _validate, read_toml
from drape_fenicsx.errors import CaseError


class DiagnosisSpec(Strict):
    name: str = Field("diagnosis", min_length=1, description="a name for the output folder")
    test: Literal["friction_rig", "bias_extension", "cantilever", "forming"] = Field(
        description="friction_rig, bias_extension, cantilever, forming")
    recordings: str | None = Field(None, description="folder of recordings, relative to the case file")
    alpha: float = Field(0.05, gt=0, le=0.2, description="0 < alpha <= 0.2")
    max_terms: int = Field(2, ge=1, le=5, description="1 .. 5")
    window_points: int = Field(6, ge=3, le=200, description="3 .. 200 points")
    candidates: list[str] | None = Field(None, min_length=1, description="keys of candidates.LIBRARY")
    consent: list[Literal["clamp_rotation"]] = Field([], description="clamp_rotation")

    @model_validator(mode="after")
    def _keys(self):
        from drape_fenicsx.diagnosis.candidates import LIBRARY

        bad = [k for k in self.candidates or [] if k not in LIBRARY]
        if bad:
            raise ValueError(f"unknown candidate(s) {bad}; library: {', '.join(LIBRARY)}")
        return self


class FrictionSpec(Strict):
    mu_initial: float = Field(0.2, gt=0, le=2, description="0 < mu <= 2")
    T_ref_C: float = Field(20.0, ge=-50, le=500, description="-50 .. 500 deg C")
    length_mm: float = Field(40.0, gt=0, description="> 0 mm")
    width_mm: float = Field(12.0, gt=0, description="> 0 mm")
    areal_weight_g_m2: float = Field(743.0, gt=0, description="> 0 g/m^2")


class BiasSpec(Strict):
    width_mm: float = Field(150.0, gt=0, description="> 0 mm")
    height_mm: float = Field(450.0, gt=0, description="> width_mm")
    exponents: list[int] = Field([1, 3], min_length=1, description="distinct odd integers >= 1")
    initial_N_per_mm: list[float] | None = Field(None, description="one value per exponent, >= 0")
    T_ref_C: float = Field(20.0, ge=-50, le=500, description="-50 .. 500 deg C")
    increments: int | None = Field(16, ge=4, le=1000, description="4 .. 1000 (None: exact)")
    card: str | None = Field(None, description="calibrated card (card.toml) as the baseline, relative to the case file")
    material: str | None = Field(None, description="material of the card, if it holds several")
    fe_correction: bool = Field(False, description="add the FE test's correction of the card at each specimen size")
    element_size_mm: float = Field(10.0, gt=0, description="> 0 mm (FE correction mesh)")

    @model_validator(mode="after")
    def _check(self):
        if self.height_mm <= self.width_mm:
            raise ValueError("height_mm must be > width_mm")
        if self.initial_N_per_mm is not None and len(self.initial_N_per_mm) != len(self.exponents):
            raise ValueError("initial_N_per_mm needs one value per exponent")
        if self.fe_correction and self.card is None:
            raise ValueError("fe_correction needs a card")
        return self


class CantileverSpec(Strict):
    D_initial_Nmm: float = Field(20.0, gt=0, description="> 0 N mm")
    T_ref_C: float = Field(20.0, ge=-50, le=500, description="-50 .. 500 deg C")
    areal_weight_g_m2: float = Field(743.0, gt=0, description="> 0 g/m^2")
    clamp: Literal["rigid", "compliant"] = Field("rigid", description="rigid (zero slope), compliant")


class FormingSpec(Strict):
    case_file: str | None = Field(None, description="a single-ply rectangle case (default demos/hemisphere.toml)")
    element_size_mm: float = Field(10.0, ge=4, le=50, description="4 .. 50 mm")
    T_centre_C: float = Field(100.0, description="deg C")
    T_edge_C: float = Field(100.0, description="deg C")
    T_ref_C: float = Field(100.0, description="deg C")
    mu_initial: float = Field(0.2, gt=0, le=1, description="0 < mu <= 1")
    holder_force_N: float | None = Field(None, gt=0, description="> 0 N (default: the case's blank-holder force)")
    cache_dir: str | None = Field(None, description="folder for cached FE runs")


MODEL_SPECS = {"friction_rig": FrictionSpec, "bias_extension": BiasSpec, "cantilever": CantileverSpec,
               "forming": FormingSpec}


class OutputSpec(Strict):
    directory: str | None = Field(None, description="output folder, relative to the case file")


class DiagnoseCase(Strict):
    diagnosis: DiagnosisSpec
    model: dict = Field(default_factory=dict, description="options of the chosen test")
    output: OutputSpec = OutputSpec()


def load_diagnose_case(path):
    file, data = read_toml(path)
    case = _validate(DiagnoseCase, data, "", file)
    model = _validate(MODEL_SPECS[case.diagnosis.test], case.model, "model", file)
    return case, model


def relative_to(case_file, name) -> Path | None:
    """A path of the case file, relative to the case file's folder (absolute paths unchanged)."""
    if name is None:
        return None
    p = Path(name)
    if p.is_absolute() or case_file is None:
        return p
    return Path(case_file).resolve().parent / p


def accepted_conditions(test: str) -> dict:
    """The conditions a test's recordings may carry (name -> ``recordings.ConditionSpec``)."""
    from drape_fenicsx.diagnosis import forward_bias, forward_cantilever, forward_friction
    from drape_fenicsx.diagnosis.recordings import ConditionSpec

    if test == "friction_rig":
        return forward_friction.CONDITIONS
    if test == "bias_extension":
        return forward_bias.CONDITIONS
    if test == "cantilever":
        return forward_cantilever.CONDITIONS
    return {"punch_speed_mm_s": ConditionSpec("mm/s", "punch speed", 1e-9, 1e4, required=True),
            "T_centre_C": ConditionSpec("deg C", "blank temperature at the centre", -100.0, 600.0),
            "T_edge_C": ConditionSpec("deg C", "blank temperature at the edge", -100.0, 600.0)}


def check_recordings(test: str, observations, model) -> None:
    """Conditions, geometry and abscissae of the recordings (CaseError naming file, key, allowed)."""
    import numpy as np

    from drape_fenicsx.diagnosis import forward_bias, forward_cantilever
    from drape_fenicsx.diagnosis.recordings import check_conditions

    check_conditions(observations, accepted_conditions(test), test)
    if test == "bias_extension":
        forward_bias.check_geometry(observations, model.width_mm, model.height_mm)
    elif test == "cantilever":
        forward_cantilever.check_abscissae(observations)
    elif test == "friction_rig":
        for o in observations:
            if o.kind == "curve" and np.any(o.x <= 0):
                raise CaseError(o.source or o.name, "x", f"speeds must be > 0 (got {o.x.min():g} mm/s)", "> 0 mm/s")


def _card_baseline(model, case_file, observations, comm):
    """The card of ``[model] card`` as the bias-extension baseline (law, test terms, FE correction)."""
    import numpy as np

    from drape_fenicsx.calibration.card import load_card

    name, entry = load_card(relative_to(case_file, model.card), model.material)
    terms = entry["terms"]
    card = {"law": entry["material"].shear, "name": name,
            "offset": terms.force_offset_N if terms is not None else 0.0,
            "slip": terms.slip_compliance_mm2_per_N if terms is not None else 0.0, "fe": {}}
    if model.fe_correction:
        from drape_fenicsx.characterisation.bias_extension import BiasExtensionTest, ideal_force
        from drape_fenicsx.characterisation.specimen_slip import specimen_grid

        sizes = {}
        for o in observations:
            W = float(o.conditions.get("width_mm", model.width_mm))
            H = float(o.conditions.get("height_mm", model.height_mm))
            sizes[(round(W, 6), round(H, 6))] = max(sizes.get((round(W, 6), round(H, 6)), 0.0), float(o.x.max()))
        for (W, H), x_max in sizes.items():
            grid = specimen_grid(x_max, W, H, 17)
            res = BiasExtensionTest(entry["material"], W, H, min(model.element_size_mm, W / 4), comm=comm).run(grid)
            dF = res.force_N - ideal_force(grid, card["law"].stress, W, H)
            card["fe"][(W, H)] = (np.concatenate([[0.0], grid]), np.concatenate([[0.0], dF]))
    return card


def build_forward(case, model, observations, case_file=None, comm=None):
    from drape_fenicsx.diagnosis import forward_bias, forward_cantilever, forward_friction

    t = case.diagnosis.test
    if t == "friction_rig":
        fm = forward_friction.FrictionRigModel(observations, length_mm=model.length_mm, width_mm=model.width_mm,
                                               T_ref_C=model.T_ref_C, mu_initial=model.mu_initial,
                                               areal_weight_g_m2=model.areal_weight_g_m2)
    elif t == "bias_extension":
        card = _card_baseline(model, case_file, observations, comm) if model.card else None
        fm = forward_bias.BiasExtensionIdealModel(observations, width_mm=model.width_mm, height_mm=model.height_mm,
                                                  exponents=tuple(model.exponents), initial=model.initial_N_per_mm,
                                                  T_ref_C=model.T_ref_C, increments=model.increments, card=card)
    elif t == "cantilever":
        fm = forward_cantilever.CantileverModel(observations, D_initial=model.D_initial_Nmm, T_ref_C=model.T_ref_C,
                                                areal_weight_g_m2=model.areal_weight_g_m2, clamp=model.clamp,
                                                consent=tuple(case.diagnosis.consent))
    else:
        from mpi4py import MPI

        from drape_fenicsx.diagnosis.forward_forming import DEFAULT_CASE, FormingSettings, LinearisedForming

        cf = str(relative_to(case_file, model.case_file)) if model.case_file else str(DEFAULT_CASE)
        st = FormingSettings(case_file=cf, element_size_mm=model.element_size_mm, T_centre_C=model.T_centre_C,
                             T_edge_C=model.T_edge_C, T_ref_C=model.T_ref_C, holder_force_N=model.holder_force_N)
        cache = relative_to(case_file, model.cache_dir)
        fm = LinearisedForming(observations, st, mu0=model.mu_initial, comm=comm or MPI.COMM_WORLD,
                               cache_dir=None if cache is None else str(cache), log=print)
    fm.consent = tuple(set(getattr(fm, "consent", ()) or ()) | set(case.diagnosis.consent))
    if case.diagnosis.candidates:
        have = {c.key for c in fm.candidates if not c.flexible}
        bad = [k for k in case.diagnosis.candidates if k not in have]
        if bad:
            raise CaseError(case_file, "diagnosis.candidates", f"{bad} cannot be expressed by the {t} model",
                            ", ".join(sorted(have)))
        keep = set(case.diagnosis.candidates)
        mechs = {c.mechanism for c in fm.candidates if c.key in keep}
        fm.candidates = [c for c in fm.candidates if c.key in keep or (c.flexible and c.mechanism in mechs)]
    return fm


def diagnose_file(case_file, recordings_dir=None, output=None, comm=None) -> dict:
    from drape_fenicsx.diagnosis.engine import diagnose
    from drape_fenicsx.diagnosis.recordings import load_recordings
    from drape_fenicsx.diagnosis.report import write_report

    case, model = load_diagnose_case(case_file)
    rec = Path(recordings_dir) if recordings_dir is not None else relative_to(case_file, case.diagnosis.recordings)
    if rec is None:
        raise CaseError(str(case_file), "diagnosis.recordings", "no recordings folder: give [diagnosis] recordings "
                        "or --recordings", "a folder of CSV + TOML sidecars, relative to the case file")
    obs = load_recordings(rec, test=case.diagnosis.test)
    check_recordings(case.diagnosis.test, obs, model)
    fm = build_forward(case, model, obs, case_file, comm)
    d = diagnose(fm, alpha=case.diagnosis.alpha, max_terms=case.diagnosis.max_terms,
                 window=case.diagnosis.window_points)
    if output is not None:
        out = Path(output)
    elif case.output.directory is not None:
        out = relative_to(case_file, case.output.directory)
    else:
        out = Path("results") / "diagnosis" / case.diagnosis.name
    extra = {"case_file": str(case_file), "recordings": str(rec)}
    reg = getattr(fm, "registration", None)
    if reg is not None:
        extra["registration"] = reg.to_dict()
    paths = {}
    if comm is None or comm.rank == 0:
        paths = write_report(d, out, title=f"Diagnosis: {case.diagnosis.name} ({case.diagnosis.test})", extra=extra)
    return {"diagnosis": d, "output": str(out), "paths": paths}
