"""Double-dome punch, die and blank holder as signed-distance tools.

The double dome is the forming benchmark of the woven-composites benchmark exercise
(Khan, Mabrouki, Vidal-Salle and Boisse, "Numerical and experimental analyses of woven
composite reinforcement forming using a hypoelastic behaviour. Application to the double
dome benchmark", J. Mater. Process. Technol. 210, 2010); the fibre-placement and wet-moulding papers form on it.

**Approximation of the benchmark geometry.** The benchmark tools are CAD spline surfaces
that are not available here. The only benchmark figure used is the die envelope of a
public tool file, 270 x 470 x 60 mm (width x length x height). Everything inside it is
our own choice, made to keep the character of the benchmark - two domes joined by a
saddle, so the part has double-curved (domes), anticlastic (saddle) and single-curved
(flanks) regions, a die with the matching opening and a flat blank holder on the flange:

=====================  ==========  ====================================================
dimension              default     meaning
=====================  ==========  ====================================================
dome_radius_mm         50          radius R of both spherical domes (= dome depth)
dome_spacing_mm        150         distance 2a between the dome centres (along x)
saddle_radius_mm       145         concave radius R_s along x between the domes;
                                   saddle depth w = sqrt((R+R_s)^2 - a^2) - R_s = 35
die_fillet_mm          10          fillet of the die opening edge
clearance_gap_mm       0.2         punch-die clearance = stack thickness + this gap
holder_margin_mm       5           holder opening beyond the end of the die fillet
holder_fillet_mm       2           fillet of the holder opening edge
die_* (L x W x H)      470x270x60  die block = the public envelope
holder_thickness_mm    20          holder plate (same footprint as the die)
=====================  ==========  ====================================================

With the defaults the punch is 250 x 100 mm in plan and 50 mm deep; the die opening is
(250 + 2c + 20) x (100 + 2c + 20) mm, the cavity is R + c deep (c = clearance) and leaves
a floor of about 9 mm in the 60 mm block.

Construction (all exact signed distances except inside the die fillet band, see
``drape_fenicsx.tooling.primitives``):

* punch: ``DoubleDome`` (domes pointing down, vertical prism above the axis). At full
  stroke its axis lies in the flange plane, so the dome walls meet the flange at 90 deg.
* die: the 470 x 270 x 60 block intersected with (the half-space under the flange minus
  the punch at full stroke dilated by the clearance c, the opening edge rounded:
  ``RoundDifference``). The clearance is therefore exactly c everywhere along the cavity
  (the offset of an exact distance is exact), and >= c in the fillet band.
* blank holder: a plate on the flange intersected with (the half-space above its face
  minus the prism of the punch section dilated by c + die fillet + margin, rounded edge);
  it presses outside the die fillet.

Frame: x along the punch (die length), y across, z up; the die top face (flange plane)
is at ``die_top_z_mm`` (default -t/2: the blank mid-plane is z = 0 for a single ply with
z0 = 0 and for a ``Laminate`` with the default stack_bottom_z = -t/2). The punch moves
along -z (displacement control), the die is fixed and the holder is force-controlled,
as in ``demos/hemisphere.toml``. Default process figures follow the wet-moulding paper (closing speed
10 mm/s, blank holder 60 N, tool-ply Coulomb friction 0.3). Units mm, N, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drape_fenicsx.case.shapes import build_shape
from drape_fenicsx.tooling.primitives import PeanutProfile
from drape_fenicsx.tools import Tool

TOOL_NAMES = ("punch", "die", "holder")


@dataclass
class DoubleDomeGeometry:
    """Dimensions of the double-dome tools (mm); see the module docstring for the sources."""

    dome_radius_mm: float = 50.0
    dome_spacing_mm: float = 150.0
    saddle_radius_mm: float = 145.0
    die_fillet_mm: float = 10.0
    clearance_gap_mm: float = 0.2
    holder_margin_mm: float = 5.0
    holder_fillet_mm: float = 2.0
    holder_thickness_mm: float = 20.0
    die_length_mm: float = 470.0
    die_width_mm: float = 270.0
    die_height_mm: float = 60.0
    punch_start_gap_mm: float = 0.5
    holder_start_gap_mm: float = 0.5
    axis_height_mm: float = 0.0

    def __post_init__(self):
        for name in ("dome_radius_mm", "saddle_radius_mm", "die_length_mm", "die_width_mm", "die_height_mm",
                     "holder_thickness_mm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DoubleDomeGeometry.{name} must be > 0")
        for name in ("dome_spacing_mm", "die_fillet_mm", "clearance_gap_mm", "holder_margin_mm",
                     "holder_fillet_mm", "punch_start_gap_mm", "holder_start_gap_mm", "axis_height_mm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"DoubleDomeGeometry.{name} must be >= 0")
        self.profile = PeanutProfile(0.5 * self.dome_spacing_mm, self.dome_radius_mm, self.saddle_radius_mm)
        if self.axis_height_mm >= self.profile.waist:
            raise ValueError("axis_height_mm must be below the saddle depth (the saddle would not reach the flange)")

    # ------------------------------------------------------------------ derived dimensions
    @property
    def saddle_depth_mm(self) -> float:
        """Depth of the saddle below the flange plane at full stroke."""
        return self.profile.waist - self.axis_height_mm

    @property
    def dome_depth_mm(self) -> float:
        """Depth of the domes below the flange plane at full stroke."""
        return self.dome_radius_mm - self.axis_height_mm

    @property
    def draft_angle_deg(self) -> float:
        """Angle of the dome walls from the vertical where they meet the flange plane."""
        return math.degrees(math.asin(self.axis_height_mm / self.dome_radius_mm))

    @property
    def punch_length_mm(self) -> float:
        return self.dome_spacing_mm + 2.0 * self.dome_radius_mm

    @property
    def punch_width_mm(self) -> float:
        return 2.0 * self.dome_radius_mm

    def clearance_mm(self, stack_thickness_mm: float) -> float:
        """Punch-die clearance at full stroke: stack thickness + gap."""
        return float(stack_thickness_mm) + self.clearance_gap_mm

    def opening_mm(self, stack_thickness_mm: float) -> tuple[float, float]:
        """Die opening (length, width) at the flange plane, fillets included.

        The rounded edge meets the flange where the distance to the closed punch is
        c + fillet radius: at horizontal radius sqrt((R + c + r)^2 - h^2) from a dome
        centre (h: axis height above the flange).
        """
        reach = self.dome_radius_mm + self.clearance_mm(stack_thickness_mm) + self.die_fillet_mm
        half = math.sqrt(reach**2 - self.axis_height_mm**2)
        return self.dome_spacing_mm + 2.0 * half, 2.0 * half

    def holder_opening_mm(self, stack_thickness_mm: float) -> tuple[float, float]:
        """Holder opening (length, width): the widest punch section grown by c + fillet + margin."""
        grow = 2.0 * (self.clearance_mm(stack_thickness_mm) + self.die_fillet_mm + self.holder_margin_mm)
        return self.punch_length_mm + grow, self.punch_width_mm + grow

    def cavity_depth_mm(self, stack_thickness_mm: float) -> float:
        return self.dome_depth_mm + self.clearance_mm(stack_thickness_mm)

    def full_stroke_mm(self, stack_thickness_mm: float) -> float:
        """Punch travel from its start (gap above the blank) to the closed position."""
        return self.dome_depth_mm + float(stack_thickness_mm) + self.punch_start_gap_mm

    def check(self, stack_thickness_mm: float):
        """Raise ValueError if the tools do not fit the die block for this stack."""
        t = float(stack_thickness_mm)
        if not t > 0:
            raise ValueError("stack_thickness_mm must be > 0")
        length, width = self.holder_opening_mm(t)
        if length >= self.die_length_mm or width >= self.die_width_mm:
            raise ValueError(f"the holder opening {length:.1f} x {width:.1f} mm does not fit the die block "
                             f"{self.die_length_mm:g} x {self.die_width_mm:g} mm")
        if self.cavity_depth_mm(t) >= self.die_height_mm:
            raise ValueError(f"the cavity ({self.cavity_depth_mm(t):.1f} mm deep) does not fit the "
                             f"{self.die_height_mm:g} mm die block")
        if self.die_fillet_mm >= self.saddle_depth_mm:
            raise ValueError("die_fillet_mm must be smaller than the saddle depth")

    # ------------------------------------------------------------------ shapes (case tables)
    def _dome_table(self, z_axis: float, extrude: str = "up") -> dict:
        return {"type": "double_dome", "center_mm": [0.0, 0.0, float(z_axis)],
                "dome_radius_mm": self.dome_radius_mm, "dome_spacing_mm": self.dome_spacing_mm,
                "saddle_radius_mm": self.saddle_radius_mm, "extrude": extrude}

    def shape_tables(self, stack_thickness_mm: float, die_top_z_mm: float | None = None) -> dict:
        """Case-file shape tables of the punch (start position), die and holder (start)."""
        t = float(stack_thickness_mm)
        self.check(t)
        zf = -0.5 * t if die_top_z_mm is None else float(die_top_z_mm)
        c = self.clearance_mm(t)
        L, W, H = self.die_length_mm, self.die_width_mm, self.die_height_mm
        za = zf + self.axis_height_mm  # punch axis at full stroke
        punch = self._dome_table(za + self.full_stroke_mm(t))
        # the fillet rounds the edge between the opening and the flange face only: the
        # rounding acts on (flange half-space, opening), the block then bounds it sharply
        # (a fillet on the whole block would also round the cavity into the die floor)
        die = {"type": "intersection", "children": [
            {"type": "box", "center_mm": [0.0, 0.0, zf - 0.5 * H], "half_extents_mm": [0.5 * L, 0.5 * W, 0.5 * H],
             "fillet_radius_mm": 0.0},
            {"type": "round_difference", "fillet_radius_mm": self.die_fillet_mm,
             "base": {"type": "plane", "point_mm": [0.0, 0.0, zf], "normal": [0.0, 0.0, 1.0]},
             "cut": {"type": "dilated", "distance_mm": c, "shape": self._dome_table(za)}}]}
        z_holder = zf + t + self.holder_start_gap_mm  # underside of the holder at the start
        Th = self.holder_thickness_mm
        holder = {"type": "intersection", "children": [
            {"type": "box", "center_mm": [0.0, 0.0, z_holder + 0.5 * Th],
             "half_extents_mm": [0.5 * L, 0.5 * W, 0.5 * Th], "fillet_radius_mm": 0.0},
            {"type": "round_difference", "fillet_radius_mm": self.holder_fillet_mm,
             "base": {"type": "plane", "point_mm": [0.0, 0.0, z_holder], "normal": [0.0, 0.0, -1.0]},
             "cut": {"type": "dilated", "distance_mm": c + self.die_fillet_mm + self.holder_margin_mm,
                     "shape": self._dome_table(zf)}}]}
        return {"punch": punch, "die": die, "holder": holder}

    def shapes(self, stack_thickness_mm: float, die_top_z_mm: float | None = None) -> dict:
        """Shape objects built from ``shape_tables`` (one source for Python and case files)."""
        return {k: build_shape(v) for k, v in self.shape_tables(stack_thickness_mm, die_top_z_mm).items()}

    # ------------------------------------------------------------------ tools
    @staticmethod
    def _friction(friction, name: str) -> float:
        if isinstance(friction, dict):
            return float(friction.get(name, 0.0))
        return float(friction)

    def _stroke(self, stroke_mm, t) -> float:
        full = self.full_stroke_mm(t)
        stroke = full if stroke_mm is None else float(stroke_mm)
        if not 0 < stroke <= full + 1e-9:
            raise ValueError(f"stroke_mm = {stroke:g} mm: must be in (0, {full:g}] mm (the full stroke closes "
                             "the tools on the stack)")
        return stroke

    def case_tables(self, stroke_mm: float | None = None, speed_mm_s: float = 10.0, holder_force_N: float = 60.0,
                    stack_thickness_mm: float | None = None, friction=0.3, die_top_z_mm: float | None = None,
                    holder_max_travel_mm: float = 20.0) -> list[dict]:
        """The ``[[tools]]`` tables of a case file (punch, die, holder).

        stroke_mm: punch travel (default: the full stroke); speed_mm_s: punch speed;
        holder_force_N: constant holder force; stack_thickness_mm: total blank thickness
        (sets the clearance and the start positions); friction: Coulomb coefficient, one
        value or {"punch": ..., "die": ..., "holder": ...}.
        """
        if stack_thickness_mm is None:
            raise ValueError("stack_thickness_mm is required (it sets the clearance and the start positions)")
        t = float(stack_thickness_mm)
        stroke = self._stroke(stroke_mm, t)
        if not speed_mm_s > 0 or not holder_force_N > 0:
            raise ValueError("speed_mm_s and holder_force_N must be > 0")
        shapes = self.shape_tables(t, die_top_z_mm)
        down = [0.0, 0.0, -1.0]
        return [
            {"name": "punch", "friction": self._friction(friction, "punch"), "shape": shapes["punch"],
             "motion": {"control": "displacement", "direction": down, "speed_mm_s": float(speed_mm_s),
                        "travel_mm": stroke}},
            {"name": "die", "friction": self._friction(friction, "die"), "shape": shapes["die"],
             "motion": {"control": "fixed"}},
            {"name": "holder", "friction": self._friction(friction, "holder"), "shape": shapes["holder"],
             "motion": {"control": "force", "direction": down, "force_N": float(holder_force_N),
                        "max_travel_mm": float(holder_max_travel_mm)}},
        ]

    def tools(self, stroke_mm: float | None = None, speed_mm_s: float = 10.0, holder_force_N: float = 60.0,
              stack_thickness_mm: float | None = None, friction=0.3, die_top_z_mm: float | None = None,
              holder_max_travel_mm: float = 20.0, penalty: float | None = None) -> list[Tool]:
        """``Tool`` objects equivalent to ``case_tables`` (same arguments; penalty in N/mm^3)."""
        from drape_fenicsx.case.base import validate
        from drape_fenicsx.case.schema import ToolSpec

        tools = []
        for spec in self.case_tables(stroke_mm, speed_mm_s, holder_force_N, stack_thickness_mm, friction,
                                     die_top_z_mm, holder_max_travel_mm):
            tool = validate(ToolSpec, spec).build(stroke_mm=spec["motion"].get("travel_mm", 0.0))
            tool.penalty = penalty
            tool.meta["geometry"] = self
            tools.append(tool)
        return tools

    def end_time_s(self, stroke_mm: float | None, speed_mm_s: float, stack_thickness_mm: float) -> float:
        return self._stroke(stroke_mm, float(stack_thickness_mm)) / float(speed_mm_s)

    # ------------------------------------------------------------------ sampling (checks, plots)
    def punch_surface_points(self, z_axis: float, n_x: int = 201, n_phi: int = 61) -> np.ndarray:
        """Points on the lower (dome) surface of the punch with its axis at height z_axis."""
        a, R = self.profile.half_spacing, self.dome_radius_mm
        x = np.linspace(-(a + R), a + R, n_x)
        rho = self._rho(x)
        phi = np.linspace(0.0, math.pi, n_phi)
        X = np.repeat(x, n_phi)
        Rho = np.repeat(rho, n_phi)
        Phi = np.tile(phi, n_x)
        return np.column_stack([X, Rho * np.cos(Phi), z_axis - Rho * np.sin(Phi)])

    def profile_half_width(self, x, below_axis_mm: float = 0.0) -> np.ndarray:
        """Half-width of the punch section (mm) at abscissa x, ``below_axis_mm`` under the axis.

        rho(x) at the axis (the widest section), sqrt(rho^2 - dz^2) below it (NaN where the
        punch does not reach that deep).
        """
        rho = self._rho(x)
        with np.errstate(invalid="ignore"):
            return np.sqrt(rho * rho - float(below_axis_mm) ** 2)

    def _rho(self, x) -> np.ndarray:
        p = self.profile
        a, R, Rs = p.half_spacing, p.radius, p.saddle_radius
        ax = np.abs(np.asarray(x, dtype=float))
        tx, _ = p.tangent_point
        dome = np.sqrt(np.maximum(R * R - (ax - a) ** 2, 0.0))
        saddle = p.yc - np.sqrt(np.maximum(Rs * Rs - ax * ax, 0.0))
        return np.where(ax >= tx, dome, saddle)

    def summary(self, stack_thickness_mm: float) -> dict:
        t = float(stack_thickness_mm)
        return {"punch_length_mm": self.punch_length_mm, "punch_width_mm": self.punch_width_mm,
                "dome_depth_mm": self.dome_depth_mm, "saddle_depth_mm": self.saddle_depth_mm,
                "draft_angle_deg": self.draft_angle_deg,
                "clearance_mm": self.clearance_mm(t), "die_opening_mm": self.opening_mm(t),
                "holder_opening_mm": self.holder_opening_mm(t), "cavity_depth_mm": self.cavity_depth_mm(t),
                "die_envelope_mm": (self.die_length_mm, self.die_width_mm, self.die_height_mm),
                "full_stroke_mm": self.full_stroke_mm(t)}
