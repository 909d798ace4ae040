"""Material cards: what a calibration found, as a TOML file a forming case and a virtual test read.

A card file holds two kinds of tables:

* ``[materials.<name>]``: exactly the keys of a forming case's material (``case.WovenSpec`` or
  ``bending_laws.WovenNonlinearBendingSpec``), so it can be pasted into a case file;
  ``validate_card`` loads it back through the case-file schema and builds the material.
* ``[characterisation.<name>]``: what the fit found about the *test* rather than the
  material, and where the card is valid (``CardTermsSpec``): the fitted force offset (a
  preload or load-cell tare), the clamp slip compliance of the bias-extension test
  (``characterisation.specimen_slip``), the specimen and data it was fitted to, the range of
  shear angles the data covered and the fit statistics. A forming run does not need it; the
  virtual tests (``drape virtual-test``) and the diagnosis (``[model] card = ...``) apply it.

Example (``drape calibrate`` writes it)::

    [materials.twintex]
    type = "woven"
    tension_warp = { stiffness_N_per_mm = 2000.0, compression_factor = 0.01 }
    ...
    [characterisation.twintex]
    test = "bias_extension"
    specimens_mm = [[150.0, 450.0]]
    force_offset_N = 0.21
    slip_compliance_mm2_per_N = 37.0
    shear_angle_range_deg = [0.0, 55.9]
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from drape_fenicsx.case import Strict, _validate
from drape_fenicsx.errors import CaseError


class CardTermsSpec(Strict):
    test: Literal["bias_extension", "picture_frame", "moment_curvature", "cantilever", "friction_rig"] = Field(
        description="bias_extension, picture_frame, moment_curvature, cantilever, friction_rig")
    specimens_mm: list[list[float]] | None = Field(None, description="[[width, height], ...] (bias extension), "
                                                                    "[[side]] (frame): the specimens fitted")
    thickness_mm: float | None = Field(None, gt=0, description="> 0 mm")
    force_offset_N: float = Field(0.0, ge=-100.0, le=100.0, description="-100 .. 100 N (applied by virtual tests)")
    force_offsets_N: list[float] | None = Field(None, description="one fitted offset per specimen (N)")
    force_offset_std_N: float | None = Field(None, ge=0, description=">= 0 N")
    slip_compliance_mm2_per_N: float = Field(0.0, ge=0.0, description=">= 0 mm^2/N (slip = c F / W)")
    slip_compliance_std_mm2_per_N: float | None = Field(None, ge=0, description=">= 0")
    shear_angle_range_deg: list[float] | None = Field(None, min_length=2, max_length=2,
                                                      description="[lowest, highest] ideal shear angle of the data")
    data_file: str = ""
    source: str = ""
    r2: float | None = None
    rms: float | None = None
    note: str = ""


# ----------------------------------------------------------------------------- TOML
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v) or math.isinf(v):
            raise ValueError("a material card cannot hold nan or inf")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(table: dict, prefix: str, inline_keys=("tension_warp", "tension_weft", "warp", "weft")) -> str:
    """TOML text of a nested dict under [prefix]; sub-dicts become sub-tables (some inline)."""
    lines = []
    subtables = []
    for k, v in table.items():
        if v is None:
            continue
        if isinstance(v, dict) and k not in inline_keys:
            subtables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    # a table holding only sub-tables needs no header of its own
    text = "\n".join([f"[{prefix}]"] + lines) + "\n" if lines or not subtables else ""
    for k, v in subtables:
        text += ("\n" if text else "") + to_toml(v, f"{prefix}.{k}", inline_keys)
    return text


def card_from_woven(material, shear_card: dict | None = None, bending_card: dict | None = None,
                    card_type: str | None = None) -> dict:
    """[materials.<name>] keys of a ``WovenFabric`` (fitted parts replace the base material's)."""
    from drape_fenicsx.materials import OrthotropicBending

    def tension(t):
        d = {"stiffness_N_per_mm": float(t.stiffness), "compression_factor": float(t.compression_factor)}
        if t.table is not None:
            d["table"] = {"x": list(t.table.x), "y": list(t.table.y)}
        return d

    if shear_card is None:
        s = material.shear
        shear_card = {}
        if s.table_deg is not None:
            shear_card["table_deg"] = {"x": list(s.table_deg.x), "y": list(s.table_deg.y)}
        else:
            shear_card["polynomial_N_per_mm"] = [float(c) for c in s.polynomial]
        if s.locking_angle_deg is not None:
            shear_card["locking_angle_deg"] = float(s.locking_angle_deg)
            shear_card["locking_stiffness_N_per_mm"] = float(s.locking_stiffness)
    card = {"type": card_type or ("woven" if bending_card is None or "D1_Nmm" in bending_card
                                  else "woven_nonlinear_bending"),
            "tension_warp": tension(material.tension[0]), "tension_weft": tension(material.tension[1]),
            "viscosity_Ns_per_mm": float(material.viscosity), "shear": shear_card}
    if bending_card is not None:
        card["bending"] = bending_card
    elif isinstance(material.bending, OrthotropicBending):
        b = material.bending
        card["bending"] = {"D1_Nmm": float(b.D1), "D2_Nmm": float(b.D2), "D12_Nmm": float(b.D12)}
        if b.D66 is not None:
            card["bending"]["D66_Nmm"] = float(b.D66)
    return card


def card_text(name: str, card: dict, comments=(), test_terms: dict | None = None) -> str:
    """The card file: comment lines, [materials.<name>] and, if given, [characterisation.<name>]."""
    head = "".join(f"# {c}\n" for c in comments)
    text = head + to_toml(card, f"materials.{name}")
    if test_terms:
        CardTermsSpec.model_validate(test_terms)  # a card always reads back
        text += "\n# what the fit found about the test (not needed by forming runs; used by drape virtual-test)\n"
        text += to_toml(test_terms, f"characterisation.{name}")
    return text


def validate_card(text: str, file=None):
    """Load a card fragment through the case-file schema; returns {name: built material}."""
    return {name: c["material"] for name, c in parse_card(text, file).items()}


def parse_card(text: str, file=None) -> dict:
    """{name: {"material": built material, "spec": validated material table, "terms": CardTermsSpec | None}}."""
    import drape_fenicsx.bending_laws  # noqa: F401  (registers woven_nonlinear_bending)
    from drape_fenicsx.case import MATERIAL_SPECS

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CaseError(file, "toml", f"not valid TOML: {err}") from None
    mats = data.get("materials")
    if not isinstance(mats, dict) or not mats:
        raise CaseError(file, "materials", "a card needs at least one [materials.<name>] table",
                        "[materials.<name>] with the keys of a forming case's material")
    unknown = sorted(set(data) - {"materials", "characterisation"})
    if unknown:
        raise CaseError(file, unknown[0], "unknown table in a card", "materials, characterisation")
    out = {}
    for name, m in mats.items():
        kind = m.get("type") if isinstance(m, dict) else None
        spec = MATERIAL_SPECS.get(kind) if isinstance(kind, str) else None
        if spec is None:
            raise CaseError(file, f"materials.{name}.type", f"unknown material type {kind!r}", ", ".join(MATERIAL_SPECS))
        v = _validate(spec, m, f"materials.{name}", file)
        out[name] = {"material": v.build(name), "spec": v, "terms": None}
    for name, t in (data.get("characterisation") or {}).items():
        if name not in out:
            raise CaseError(file, f"characterisation.{name}", "no [materials] table of that name", ", ".join(out))
        out[name]["terms"] = _validate(CardTermsSpec, t, f"characterisation.{name}", file)
    return out


def load_card(path, material: str | None = None) -> tuple[str, dict]:
    """(name, entry of ``parse_card``) of a card file; ``material`` picks one of several."""
    path = Path(path)
    if not path.is_file():
        raise CaseError(str(path), "file", "card file not found", "an existing TOML file (drape calibrate writes card.toml)")
    cards = parse_card(path.read_text(), str(path))
    if material is None:
        if len(cards) > 1:
            raise CaseError(str(path), "materials", "the card holds several materials: name one", ", ".join(cards))
        material = next(iter(cards))
    if material not in cards:
        raise CaseError(str(path), "materials", f"no material {material!r} in the card", ", ".join(cards))
    return material, cards[material]
