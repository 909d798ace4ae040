"""Calibration models: parameter vector -> predicted observables on the measurement points.

* ``BiasExtensionModel``: the FE bias-extension test in the loop (``characterisation``),
  the shear law parametrised with Constants (``laws``), optional force offset and clamp slip;
  ``IdealBiasExtensionModel``: the same parameters with the closed-form pin-joint kinematics.
* ``PictureFrameModel``: the FE picture-frame test in the loop.
* ``MomentCurvatureModel``: a moment-curvature law against a characterised curve (the
  law itself is the model: the measurement already is a material-level curve).

Every model is a plain callable p -> (n,) array plus ``parameters`` (list of ``Parameter``),
so it plugs into ``CalibrationProblem`` directly and can be wrapped (``LinearisedModel``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from mpi4py import MPI

from drape_fenicsx.calibration.core import Parameter


def _output_grid(x_data, x_max: float, increments: int) -> np.ndarray:
    """Measurement points plus a uniform grid, so no increment exceeds x_max / increments."""
    grid = np.linspace(x_max / increments, x_max, increments)
    pts = np.unique(np.concatenate([np.asarray(x_data, float), grid]))
    return pts[pts > 1e-12]


def _at(x_data, x_out, y_out) -> np.ndarray:
    """Values at the measurement points (exact hits; 0 at x = 0)."""
    x_data = np.asarray(x_data, float)
    out = np.zeros_like(x_data)
    pos = x_data > 1e-12
    idx = np.searchsorted(x_out, x_data[pos])
    out[pos] = np.asarray(y_out)[idx]
    return out


def _test_term_parameters(force_offset: bool, offset_initial: float, slip: bool, slip_initial: float) -> list:
    """The parameters a bias-extension fit may add to the shear law: force offset and clamp slip."""
    out = []
    if force_offset:
        out.append(Parameter("force_offset", float(offset_initial), -10.0, 10.0, "N", typical=0.1,
                             description="constant force (preload / load-cell tare) added to the force"))
    if slip:
        out.append(Parameter("slip_compliance", float(slip_initial), 0.0, 1.0e4, "mm^2/N", typical=10.0,
                             description="yarn slip in and near the clamps per line load F/W "
                                         "(characterisation.specimen_slip)"))
    return out


class _BiasTerms:
    """Splits p into (law, force offset, slip compliance) for both bias-extension models."""

    def _init_terms(self, shear, force_offset, offset_initial, slip, slip_initial):
        self.shear = shear
        self.force_offset, self.slip = bool(force_offset), bool(slip)
        self.k_law = len(shear.parameters)
        self.parameters = list(shear.parameters) + _test_term_parameters(self.force_offset, offset_initial,
                                                                         self.slip, slip_initial)

    @property
    def fe_free_columns(self) -> tuple:
        """Parameter indices whose derivative needs no new FE run (offset, slip: post-processing)."""
        return tuple(range(self.k_law, len(self.parameters)))

    def split(self, p):
        p = np.asarray(p, dtype=float)
        i = self.k_law
        offset = float(p[i]) if self.force_offset else 0.0
        slip = float(p[i + self.force_offset]) if self.slip else 0.0
        return p[: self.k_law], offset, slip


class BiasExtensionModel(_BiasTerms):
    """Grip force (N) at the measured crosshead displacements, from the FE bias-extension test.

    Args:
        base_material: ``WovenFabric`` whose fibre tension (and bending, unused) is kept.
        shear: ``laws.ShearPolynomial`` or ``laws.ShearTable`` (the parameters fitted).
        width_mm, height_mm, element_size_mm: specimen and mesh (see ``BiasExtensionTest``).
        displacements_mm: the measurement points (crosshead displacement, mm).
        increments: number of load increments, uniform in the ideal zone-A shear angle (dense
            where the force rises steeply); the force at the measurement points is the PCHIP
            interpolant of the FE curve (the test is path independent for rate-independent
            laws). ``increments=None``: one increment per measurement point.
        force_offset: add a fitted constant force (N): a preload or tare the law cannot
            describe (tau(0) = 0 gives zero force at zero displacement).
        slip: add a fitted clamp slip compliance c_w (mm^2/N, ``specimen_slip``): the
            crosshead moves by the grip displacement plus c_w F / W.

    The FE test depends on the shear-law parameters only: runs are cached by them, so the
    offset and slip columns of a finite-difference Jacobian cost no FE run.
    """

    def __init__(self, base_material, shear, width_mm: float, height_mm: float, displacements_mm,
                 element_size_mm: float = 10.0, increments: int | None = None, force_offset: bool = False,
                 offset_initial: float = 0.0, comm=MPI.COMM_WORLD, petsc_options=None, thickness_mm: float = 1.0,
                 slip: bool = False, slip_initial: float = 0.0):
        self._init_terms(shear, force_offset, offset_initial, slip, slip_initial)
        self.x = np.asarray(displacements_mm, dtype=float)
        self.W, self.H = float(width_mm), float(height_mm)
        self.increments = increments
        self.base_material, self.element_size = base_material, float(element_size_mm)
        self.thickness, self.petsc_options = float(thickness_mm), petsc_options
        self.comm = comm
        self.test = self._build(comm)
        self._runs_cache: dict = {}
        self.last_result = None
        self.runs = 0
        self.run_time_s = 0.0

    def _build(self, comm):
        import dataclasses

        from drape_fenicsx.characterisation.bias_extension import BiasExtensionTest

        mesh = BiasExtensionTest.default_mesh(comm, self.W, self.H, self.element_size)
        law, setter = self.shear.ufl_law(mesh)
        material = dataclasses.replace(self.base_material, shear=law)
        test = BiasExtensionTest(material, self.W, self.H, self.element_size, thickness_mm=self.thickness,
                                 mesh=(mesh, None), comm=comm, petsc_options=self.petsc_options)
        test.set_law = setter
        return test

    def on_comm(self, comm) -> "BiasExtensionModel":
        """The same model with the FE test on another communicator (parallel finite differences)."""
        import copy

        other = copy.copy(self)
        other.comm, other.test, other._runs_cache = comm, other._build(comm), {}
        other.runs, other.run_time_s = 0, 0.0
        return other

    def specimen_reach(self, p) -> float:
        """Grip displacement the FE test must reach so that, with the slip, the crosshead reaches
        the last measured point (closed-form estimate, 2 % + 0.5 mm margin; never beyond it)."""
        from drape_fenicsx.characterisation.specimen_slip import ideal_crosshead_force

        law, _, slip = self.split(p)
        x_max = float(self.x.max())
        if slip == 0.0:
            return x_max
        F = float(ideal_crosshead_force(np.array([x_max]), self.shear.shear_law(law).stress, self.W, self.H, slip)[0])
        if not np.isfinite(F):
            return x_max
        return min(x_max, 1.02 * (x_max - slip * F / self.W) + 0.5)

    def grid(self, reach: float) -> np.ndarray:
        """Grip displacements of an FE run up to ``reach``."""
        from drape_fenicsx.characterisation.specimen_slip import specimen_grid

        if self.increments is None:
            pts = self.x[(self.x > 1e-12) & (self.x < reach)]
            return np.unique(np.append(pts, reach))
        return specimen_grid(reach, self.W, self.H, int(self.increments) + 1)

    def run(self, p, snapshots_mm=(), reach: float | None = None):
        """The full FE result (``BiasExtensionResult``) at parameters p, on its grip-displacement grid."""
        import time

        law, _, _ = self.split(p)
        key = law.tobytes()
        reach = self.specimen_reach(p) if reach is None else reach
        hit = self._runs_cache.get(key)
        if hit is not None and hit.displacement_mm[-1] >= reach - 1e-9 and not snapshots_mm:
            self.last_result = hit
            return hit
        t0 = time.perf_counter()
        self.test.set_law(law)
        self.runs += 1
        self.last_result = self.test.run(self.grid(reach), snapshots_mm=snapshots_mm)
        self.run_time_s += time.perf_counter() - t0
        self._runs_cache = {key: self.last_result}  # the latest run only: FD columns reuse it
        return self.last_result

    def __call__(self, p) -> np.ndarray:
        from drape_fenicsx.characterisation.specimen_slip import force_at_crosshead

        _, offset, slip = self.split(p)
        reach = self.specimen_reach(p)
        x_max = float(self.x.max())
        for _ in range(4):
            res = self.run(p, reach=reach)
            f = force_at_crosshead(self.x, res.displacement_mm, res.force_N, self.W, slip)
            if not np.any(np.isnan(f)) or reach >= x_max:
                break
            # the FE curve plus its slip falls short of the last point: pull the specimen further
            reach = min(x_max, reach + 0.25 * (x_max - reach) + 1.0)
        return f + offset

    def ideal(self) -> "IdealBiasExtensionModel":
        """The closed-form model with the same parameters (start point and defect correction)."""
        m = IdealBiasExtensionModel(self.shear, self.W, self.H, self.x)
        m.force_offset, m.slip, m.parameters = self.force_offset, self.slip, list(self.parameters)
        return m


class IdealBiasExtensionModel(_BiasTerms):
    """Grip force of the ideal pin-joint kinematics (closed form, ``bias_extension.ideal_force``).

    Same parameters as ``BiasExtensionModel``; microseconds per evaluation, so it gives the
    starting point of the FE fit (and the size of the FE correction is itself a result).
    """

    def __init__(self, shear, width_mm: float, height_mm: float, displacements_mm, force_offset: bool = False,
                 offset_initial: float = 0.0, slip: bool = False, slip_initial: float = 0.0):
        self._init_terms(shear, force_offset, offset_initial, slip, slip_initial)
        self.W, self.H = float(width_mm), float(height_mm)
        self.x = np.asarray(displacements_mm, dtype=float)

    def __call__(self, p) -> np.ndarray:
        from drape_fenicsx.characterisation.specimen_slip import ideal_crosshead_force

        law_p, offset, slip = self.split(p)
        law = self.shear.shear_law(law_p)
        return ideal_crosshead_force(self.x, law.stress, self.W, self.H, slip) + offset


class PictureFrameModel:
    """Crosshead force (N) at the measured displacements from the FE picture-frame test."""

    def __init__(self, base_material, shear, side_mm: float, displacements_mm, element_size_mm: float = 10.0,
                 increments: int = 10, misalignment_deg: float = 0.0, comm=MPI.COMM_WORLD, petsc_options=None):
        self.shear = shear
        self.x = np.asarray(displacements_mm, dtype=float)
        self.x_out = _output_grid(self.x, float(self.x.max()), increments)
        self.side, self.element_size = float(side_mm), float(element_size_mm)
        self.misalignment, self.petsc_options = float(misalignment_deg), petsc_options
        self.base_material = base_material
        self.test, self._set = self._build(comm)
        self.parameters = list(shear.parameters)
        self.runs = 0

    def _build(self, comm):
        from drape_fenicsx.characterisation.picture_frame import PictureFrameTest
        from drape_fenicsx.meshes.blank import structured_rectangle

        n = max(1, int(round(self.side / self.element_size)))
        mesh = structured_rectangle(comm, self.side, self.side, n, n, center=(0.5 * self.side, 0.5 * self.side))
        law, setter = self.shear.ufl_law(mesh[0])
        material = dataclasses.replace(self.base_material, shear=law)
        return PictureFrameTest(material, self.side, self.element_size, self.misalignment, mesh=mesh, comm=comm,
                                petsc_options=self.petsc_options), setter

    def on_comm(self, comm) -> "PictureFrameModel":
        """The same model with the FE test on another communicator (parallel finite differences)."""
        import copy

        other = copy.copy(self)
        other.test, other._set = other._build(comm)
        other.runs = 0
        return other

    def __call__(self, p) -> np.ndarray:
        self._set(np.asarray(p, float))
        self.runs += 1
        res = self.test.run(self.x_out)
        return _at(self.x, self.x_out, res.force_N)

    def ideal(self):
        """Homogeneous pure shear of aligned fibres (closed form; exact for misalignment 0)."""
        from drape_fenicsx.characterisation.picture_frame import ideal_force

        def model(p):
            return ideal_force(self.x, self.shear.shear_law(np.asarray(p, float)).stress, self.side)
        return model


class MomentCurvatureModel:
    """Moment per unit width (N mm/mm) of a ``laws.SofteningBendingLaw`` at measured curvatures."""

    def __init__(self, law, curvature_per_mm):
        self.law = law
        self.x = np.asarray(curvature_per_mm, dtype=float)
        self.parameters = list(law.parameters)

    def __call__(self, p) -> np.ndarray:
        return self.law.moment(p, self.x)


class SpecimenSet:
    """Bias-extension curves of several specimen sizes of one fabric, fitted with one shear law.

    ``members``: ``BiasExtensionModel`` (or ``IdealBiasExtensionModel``) objects built with the
    same law parametrisation and the same slip flag, each on its own curve. Parameters: the
    law, then one force offset per specimen (a tare belongs to a test, not to the fabric),
    then the shared clamp slip compliance. The output is the concatenation of the members'
    curves in member order. With one member this is the member itself (same parameter names).
    """

    def __init__(self, members):
        self.members = list(members)
        first = self.members[0]
        self.k_law, self.force_offset, self.slip = first.k_law, first.force_offset, first.slip
        self.parameters = list(first.parameters[: self.k_law])
        n = len(self.members)
        if self.force_offset:
            for i, m in enumerate(self.members):
                p = m.parameters[self.k_law]
                self.parameters.append(dataclasses.replace(p, name=p.name if n == 1 else f"{p.name}_{i + 1}",
                                                           description=f"{p.description} (specimen {i + 1}: "
                                                                       f"{m.W:g} x {m.H:g} mm)"))
        if self.slip:
            self.parameters.append(first.parameters[-1])

    @property
    def fe_free_columns(self) -> tuple:
        return tuple(range(self.k_law, len(self.parameters)))

    @property
    def runs(self) -> int:
        return sum(getattr(m, "runs", 0) for m in self.members)

    def member_parameters(self, p, i) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        out = [p[: self.k_law]]
        n = len(self.members)
        if self.force_offset:
            out.append(p[self.k_law + i: self.k_law + i + 1])
        if self.slip:
            out.append(p[self.k_law + (n if self.force_offset else 0):][:1])
        return np.concatenate(out)

    def __call__(self, p) -> np.ndarray:
        return np.concatenate([m(self.member_parameters(p, i)) for i, m in enumerate(self.members)])

    def on_comm(self, comm) -> "SpecimenSet":
        return SpecimenSet([m.on_comm(comm) for m in self.members])

    def ideal(self) -> "SpecimenSet":
        return SpecimenSet([m.ideal() for m in self.members])
