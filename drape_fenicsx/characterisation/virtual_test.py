"""``drape virtual-test``: run a virtual characterisation test with a material card and write the curve.

The card is the file ``drape calibrate`` writes (``calibration.card``): the material of
``[materials.<name>]`` and, for the bias-extension test, the test terms of
``[characterisation.<name>]`` (force offset and clamp slip compliance), which are applied
unless ``--no-test-terms`` is given. For the friction rig the card (or any TOML file) holds an
``[interface]`` table with the keys of a tool's ``interface`` in a case file.

Tests and the curve written (CSV with '#' comment lines naming the card and the settings):

* ``bias-extension --width-mm W --height-mm H --to-mm D``: crosshead displacement (mm),
  force (N), ideal zone-A shear angle of the specimen displacement (deg), grip (specimen)
  displacement (mm);
* ``picture-frame --side-mm L --to-mm D``: crosshead displacement, force, frame shear angle;
* ``cantilever --length-mm L --width-mm B --areal-weight-g-m2 m``: the deflected midline
  under self-weight: arc length s (mm, from the clamp), x, z (mm) and the deflection -z;
  the tip deflection and Peirce's bending length are printed;
* ``friction-rig --pressures-MPa ... --speeds-mm-s ...``: pull force (N), shear stress
  (MPa) and mu at every (pressure, speed, temperature).

Every FE test runs the forming engine itself (``BiasExtensionTest``, ``PictureFrameTest``,
``CantileverTest``, ``friction_rig.PullThroughRig``). Units: mm, N, s, MPa, deg C.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from mpi4py import MPI

from drape_fenicsx.errors import CaseError


def _header(lines: list[str]) -> str:
    return "".join(f"# {ln}\n" for ln in lines)


def write_curve(path, columns: dict, comments: list[str]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    rows = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    with open(path, "w", newline="") as fh:
        fh.write(_header(comments))
        w = csv.writer(fh)
        w.writerow(names)
        for r in rows:
            w.writerow([f"{v:.8g}" for v in r])
    return path


def _positive(value, key, what="> 0"):
    if value is None or not (math.isfinite(value) and value > 0):
        raise CaseError("command line", key, f"must be {what} (got {value})", what)
    return float(value)


def bias_extension(card, width_mm, height_mm, to_mm, *, material=None, points=30, element_size_mm=None,
                   thickness_mm=None, test_terms=True, comm=MPI.COMM_WORLD) -> dict:
    from drape_fenicsx.calibration.card import load_card
    from drape_fenicsx.characterisation.bias_extension import BiasExtensionTest, ideal_shear_angle, locking_displacement
    from drape_fenicsx.characterisation.specimen_slip import force_at_crosshead, specimen_grid

    W, H, d_max = (_positive(width_mm, "--width-mm"), _positive(height_mm, "--height-mm"),
                   _positive(to_mm, "--to-mm"))
    if H <= W:
        raise CaseError("command line", "--height-mm", f"must be > --width-mm ({W:g})", f"> {W:g} mm")
    lock = locking_displacement(W, H)
    if d_max >= lock:
        raise CaseError("command line", "--to-mm", f"{d_max:g} mm closes zone A of a {W:g} x {H:g} mm specimen",
                        f"< {lock:.1f} mm")
    name, entry = load_card(card, material)
    terms = entry["terms"] if test_terms else None
    slip = terms.slip_compliance_mm2_per_N if terms is not None else 0.0
    offset = terms.force_offset_N if terms is not None else 0.0
    t = thickness_mm or (terms.thickness_mm if terms is not None and terms.thickness_mm else 1.0)
    h = element_size_mm or max(W / 30.0, 5.0)
    n = max(1, int(round(W / h)))
    h = W / n
    if not math.isclose(round(H / h) * h, H, rel_tol=1e-9):
        raise CaseError("command line", "--element-size-mm", f"{h:g} mm cells do not fit {W:g} x {H:g} mm",
                        "a size that divides both the width and the height (square cells)")
    test = BiasExtensionTest(entry["material"], W, H, h, thickness_mm=t, comm=comm, slip_compliance_mm2_per_N=slip)
    grid = specimen_grid(d_max, W, H, int(points) + 1)
    res = test.run(grid)
    d = np.linspace(d_max / points, d_max, int(points))
    F = force_at_crosshead(d, res.displacement_mm, res.force_N, W, slip) + offset
    ok = np.isfinite(F)
    d_spec = np.interp(d[ok], res.crosshead_mm, res.displacement_mm)
    return {"name": name, "columns": {"displacement_mm": d[ok], "force_N": F[ok],
                                      "ideal_shear_angle_deg": np.degrees(ideal_shear_angle(d_spec, W, H)),
                                      "specimen_displacement_mm": d_spec},
            "comments": [f"virtual bias-extension test, {W:g} x {H:g} mm, {h:g} mm crossed mesh, card {card} "
                         f"(material {name})",
                         f"test terms applied: force offset {offset:g} N, clamp slip {slip:g} mm^2/N"
                         if terms is not None else "test terms: none applied",
                         f"FE: {res.stats['increments']} increments, {res.stats['newton_iterations']} Newton iterations, "
                         f"{res.stats['wall_time_s']:.1f} s"]}


def picture_frame(card, side_mm, to_mm, *, material=None, points=20, element_size_mm=None, misalignment_deg=0.0,
                  comm=MPI.COMM_WORLD) -> dict:
    from drape_fenicsx.calibration.card import load_card
    from drape_fenicsx.characterisation.picture_frame import PictureFrameTest, frame_shear_angle

    L, d_max = _positive(side_mm, "--side-mm"), _positive(to_mm, "--to-mm")
    if d_max >= (2.0 - math.sqrt(2.0)) * L:
        raise CaseError("command line", "--to-mm", f"{d_max:g} mm closes a {L:g} mm frame",
                        f"< {(2.0 - math.sqrt(2.0)) * L:.1f} mm")
    name, entry = load_card(card, material)
    h = element_size_mm or max(L / 20.0, 5.0)
    d = np.linspace(d_max / points, d_max, int(points))
    res = PictureFrameTest(entry["material"], L, h, float(misalignment_deg), comm=comm).run(d)
    return {"name": name, "columns": {"displacement_mm": d, "force_N": res.force_N,
                                      "frame_shear_angle_deg": np.degrees(frame_shear_angle(d, L)),
                                      "max_fibre_strain": res.max_fibre_strain},
            "comments": [f"virtual picture-frame test, side {L:g} mm, misalignment {misalignment_deg:g} deg, "
                         f"card {card} (material {name})"]}


def cantilever(card, length_mm, width_mm, areal_weight_g_m2, *, material=None, element_size_mm=None,
               increments=10, thickness_mm=1.0, comm=MPI.COMM_WORLD) -> dict:
    from drape_fenicsx.calibration.card import load_card
    from drape_fenicsx.characterisation.cantilever import CantileverTest

    L, b = _positive(length_mm, "--length-mm"), _positive(width_mm, "--width-mm")
    m = _positive(areal_weight_g_m2, "--areal-weight-g-m2")
    name, entry = load_card(card, material)
    if getattr(entry["material"], "bending", None) is None:
        raise CaseError(str(card), f"materials.{name}.bending", "the cantilever test needs a bending law",
                        "a [materials.<name>.bending] table")
    h = element_size_mm or max(L / 40.0, 2.0)
    res = CantileverTest(entry["material"], L, b, m, thickness_mm=thickness_mm, element_size_mm=h,
                         increments=int(increments), comm=comm).run()
    x, z = res.midline_x, res.midline_z
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(z)))])
    return {"name": name, "columns": {"s_mm": s, "x_mm": x, "z_mm": z, "deflection_mm": -z},
            "comments": [f"virtual cantilever, overhang {L:g} mm, width {b:g} mm, {m:g} g/m^2, card {card} "
                         f"(material {name}); s = arc length from the clamp",
                         f"tip deflection {res.tip_deflection_mm[-1]:.3f} mm, chord angle {res.chord_angle_deg[-1]:.2f} deg, "
                         f"Peirce bending length {res.peirce_bending_length_mm:.2f} mm"]}


def friction_rig(card, pressures_MPa, speeds_mm_s, temperatures_C=(20.0,), *, length_mm=40.0, width_mm=12.0,
                 comm=MPI.COMM_SELF) -> dict:
    import tomllib

    from drape_fenicsx.case import Strict, validate
    from drape_fenicsx.case.interfaces import InterfaceSpec
    from drape_fenicsx.friction_rig import PullThroughRig

    class _InterfaceFile(Strict):  # the [interface] table of a tool in a case file
        interface: InterfaceSpec

    path = Path(card)
    if not path.is_file():
        raise CaseError(str(path), "file", "file not found", "a TOML file with an [interface] table")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise CaseError(str(path), "toml", f"not valid TOML: {err}") from None
    if "interface" not in data:
        raise CaseError(str(path), "interface", "no [interface] table", "the keys of a tool's interface in a case file")
    spec = validate(_InterfaceFile, {"interface": data["interface"]}, "", str(path)).interface
    for key, vals in (("--pressures-MPa", pressures_MPa), ("--speeds-mm-s", speeds_mm_s)):
        for v in vals:
            _positive(v, key)
    rig = PullThroughRig(spec.build(), length_mm=length_mm, width_mm=width_mm, comm=comm)
    try:
        pts = rig.sweep(list(pressures_MPa), list(speeds_mm_s), list(temperatures_C))
    finally:
        rig.destroy()
    return {"name": str(spec.law), "columns": {
        "pressure_MPa": [p.pressure_MPa for p in pts], "speed_mm_s": [p.speed_mm_s for p in pts],
        "temperature_C": [p.temperature_C for p in pts], "force_N": [p.pull_force_N for p in pts],
        "tau_MPa": [p.tau_MPa for p in pts], "mu": [p.mu for p in pts]},
        "comments": [f"virtual pull-through rig, strip {length_mm:g} x {width_mm:g} mm, both faces; law "
                     f"{spec.law} from {card}"]}


TESTS = {"bias-extension": bias_extension, "picture-frame": picture_frame, "cantilever": cantilever,
         "friction-rig": friction_rig}


def run(test: str, output, comm=MPI.COMM_WORLD, **kwargs) -> dict:
    """Run one virtual test and write its curve (rank 0); returns the result dict."""
    out = TESTS[test](comm=comm if test != "friction-rig" else MPI.COMM_SELF, **kwargs)
    if comm.rank == 0:
        write_curve(output, out["columns"], out["comments"])
    out["output"] = str(output)
    return out
