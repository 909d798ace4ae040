"""``extends = "base.toml"``: a case on top of another. Tables merge key by key, arrays of tables
(plies, tools) replace the base's; a missing base or a cycle is a CaseError naming the key."""

import pytest

from conftest import REPO
from drape_fenicsx.case import load_case
from drape_fenicsx.errors import CaseError


def test_layup_variant_replaces_plies_and_merges_tables(tmp_path):
    variant = load_case(REPO / "demos" / "double_dome_45_90_45.toml")
    base = load_case(REPO / "demos" / "double_dome.toml")
    assert [p.fibre_angles_deg for p in variant.plies] == [[45.0, 135.0], [90.0, 180.0], [45.0, 135.0]]
    assert variant.solver.scheme == "explicit" and base.solver.scheme == "implicit"
    # merged tables keep the base's other keys; tools come from the base unchanged
    assert variant.mesh.size_x_mm == base.mesh.size_x_mm and variant.mesh.element_size_mm == 10.0
    assert variant.solver.friction_regularisation_mm_s == base.solver.friction_regularisation_mm_s
    assert [t.name for t in variant.tools] == [t.name for t in base.tools]
    assert variant.tools[0].shape == base.tools[0].shape


def test_missing_base_and_cycles_are_case_errors(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text('extends = "nowhere.toml"\n')
    with pytest.raises(CaseError) as err:
        load_case(a)
    assert err.value.key == "extends" and "not found" in str(err.value)
    a.write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(CaseError) as err:
        load_case(a)
    assert "extends itself" in str(err.value)
    a.write_text("extends = 3\n")
    with pytest.raises(CaseError) as err:
        load_case(a)
    assert err.value.key == "extends"


FORMING_CASES = sorted(p.name for p in (REPO / "demos").glob("*.toml")
                       if p.name.startswith(("double_dome", "hemisphere", "segmented_stamps")))


@pytest.mark.parametrize("name", FORMING_CASES)
def test_every_demo_case_file_is_valid(name):
    """The demos' forming case files (also those only the benchmarks run) load without an error."""
    case = load_case(REPO / "demos" / name)
    assert case.plies and case.tools


def test_the_layup_cases_differ_from_the_base_case_in_their_plies_only():
    base = load_case(REPO / "demos" / "double_dome.toml")
    for name in ("double_dome_45_90_45.toml", "double_dome_ud_quasi_isotropic.toml"):
        variant = load_case(REPO / "demos" / name)
        assert [t.name for t in variant.tools] == [t.name for t in base.tools], name
        # the same process, except that a layup may stop at a press force limit
        assert variant.process.model_copy(update={"stroke_force_limit_N": None}) == base.process, name
