"""Reading a case: TOML -> validated ``Case``, with the checks that relate its tables.

Every bad value raises one ``CaseError`` naming the file, the key and the allowed range,
identically on every MPI rank (each rank validates the same file), so a bad case never hangs a
parallel run. Importing this module imports every spec module (materials, shapes, interface
laws, temperature): every type a case can name is known, whoever wrote the file.
"""

from __future__ import annotations

from pathlib import Path

from drape_fenicsx.case.base import read_toml, validate
from drape_fenicsx.case.schema import Case
from drape_fenicsx.errors import CaseError


def load_case(path) -> Case:
    """Read and validate a case file (with the file it ``extends``, if any)."""
    file, data = read_toml(path)
    return parse_case(extended(data, file), file)


def extended(data: dict, file: str, _seen=()) -> dict:
    """A case table with ``extends = "base.toml"`` on top of its base (path relative to the file):
    tables are merged key by key, everything else (values, arrays, arrays of tables such as
    ``[[plies]]`` or ``[[tools]]``) replaces the base's. A variant of a case (another layup,
    the other solver scheme) is then a few lines. Paths inside the base are read relative to the
    extending file, as if its tables were written there."""
    if "extends" not in data:
        return data
    data = dict(data)
    base = data.pop("extends")
    if not isinstance(base, str):
        raise CaseError(file, "extends", f"{base!r} is not a file name", "a TOML file name, relative to this file")
    path = (Path(file).parent / base).resolve()
    if str(path) in _seen:
        raise CaseError(file, "extends", f"{base!r} extends itself (through {len(_seen)} files)", "no cycles")
    if not path.is_file():
        raise CaseError(file, "extends", f"{base!r} not found (looked for {path})", "an existing TOML case file")
    base_file, base_data = read_toml(path)
    return _merged(extended(base_data, base_file, (*_seen, str(Path(file).resolve()))), data)


def _merged(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_case(data: dict, file: str | None = None) -> Case:
    """Validate a parsed case table (``file`` names it in errors and resolves relative paths)."""
    case = validate(Case, data, "", file, context={"file": file})
    case._file = None if file is None else str(file)
    check_references(case, file)
    return case


def _check_outlines(case: Case, file):
    """Blank and patch polygons: simple, finite, non-degenerate, larger than one element (on every
    rank, before any mesh is built: the mesher runs on rank 0 only)."""
    from drape_fenicsx.meshes.quality import validate_element_size, validate_outline

    try:
        if case.mesh.kind == "polygon":
            xy = validate_outline(case.mesh.outline_mm, "mesh.outline_mm")
            validate_element_size(case.mesh.element_size_mm, xy, "mesh.element_size_mm")
        for i, p in enumerate(case.plies):
            if p.outline_mm is not None:
                xy = validate_outline(p.outline_mm, f"plies[{i}].outline_mm")
                validate_element_size(case.mesh.element_size_mm, xy, "mesh.element_size_mm")
    except CaseError as err:
        raise err.in_file(file) from None


def check_references(case: Case, file=None):
    """Names and indices that point from one table to another, and the stroke tool."""
    names = [t.name for t in case.tools]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise CaseError(file, f"tools[{i}].name", f"duplicate tool name {n!r}", "unique names")
    _check_outlines(case, file)
    n_stages = max(1, len(case.process.stages))
    for i, p in enumerate(case.plies):
        if p.stage > n_stages:
            raise CaseError(file, f"plies[{i}].stage", f"stage {p.stage} is not defined",
                            f"1..{n_stages} (one [[process.stages]] entry per stage)")
        if p.material not in case.materials:
            raise CaseError(file, f"plies[{i}].material", f"unknown material {p.material!r}",
                            ", ".join(case.materials) or "a name defined under [materials]")
    for i, t in enumerate(case.tools):
        for k in t.layers or ():
            if not 0 <= k < len(case.plies):
                raise CaseError(file, f"tools[{i}].layers", f"no ply with index {k}",
                                f"0..{len(case.plies) - 1} (plies listed bottom to top)")
    if case.process.stroke_tool not in names:
        raise CaseError(file, "process.stroke_tool", f"no tool named {case.process.stroke_tool!r}",
                        ", ".join(names))
    st = case.tools[names.index(case.process.stroke_tool)]
    if st.motion.control != "displacement":
        raise CaseError(file, "process.stroke_tool", "the stroke tool must be displacement-controlled",
                        "a tool with motion.control = 'displacement'")
    if st.motion.travel_table is not None and max(st.motion.travel_table.y) < case.process.stroke_mm - 1e-9:
        raise CaseError(file, f"tools[{names.index(st.name)}].motion.travel_table",
                        f"the table never reaches the stroke of {case.process.stroke_mm} mm",
                        f"max travel >= process.stroke_mm = {case.process.stroke_mm}")
