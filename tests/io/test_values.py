"""One boolean parser for every file format (bonemech.io.values), and its callers' spellings."""

from __future__ import annotations

import pytest

from bonemech.errors import DataError, ModelError
from bonemech.io.values import SWITCH_BOOL, TRUE_FALSE, XML_BOOL, YES_NO_BOOL, bool_value, parse_bool


@pytest.mark.parametrize("table, text, value", [
    (XML_BOOL, " True ", True), (XML_BOOL, "0", False), (XML_BOOL, "yes", None),
    (YES_NO_BOOL, "YES", True), (YES_NO_BOOL, "no", False), (YES_NO_BOOL, "on", None),
    (SWITCH_BOOL, "on", True), (SWITCH_BOOL, "Off", False), (SWITCH_BOOL, "1", None),
    (TRUE_FALSE, "false", False), (TRUE_FALSE, "1", None),
])
def test_each_table_takes_its_spellings(table, text, value):
    assert bool_value(text, table) is value


def test_a_bad_value_names_the_element_and_the_accepted_spellings():
    with pytest.raises(DataError, match=r"<use_x> \(f\.xml, line 3\): expected true or false \(true, false, 1, 0\), "
                                        r"found 'maybe'; fix the value"):
        parse_bool("maybe", "<use_x> (f.xml, line 3)")
    with pytest.raises(ModelError, match=r"expected true or false \(true, false\), found '1'"):
        parse_bool("1", "<ignore_passive_fiber_force>", TRUE_FALSE, error=ModelError)


def _node(xml):
    from bonemech.io.xml import parse_xml_string

    return parse_xml_string(xml, "f.xml")


@pytest.mark.parametrize("text, value", [("true", True), ("0", False), (" 1 ", True), ("yes", DataError)])
def test_setup_flags_take_opensim_spellings(text, value, tmp_path):
    from bonemech.io.setup import _Fields

    f = _Fields(_node(f"<S><use_model_force_set>{text}</use_model_force_set></S>"), tmp_path, "f.xml")
    if value is DataError:
        with pytest.raises(DataError, match=r"<use_model_force_set>.*f\.xml.*expected true or false"):
            f.flag("use_model_force_set", True)
    else:
        assert f.flag("use_model_force_set", not value) is value
    assert f.flag("absent", True) is True


@pytest.mark.parametrize("text, value", [("True", True), ("no", False), ("1", True), ("on", DataError)])
def test_external_loads_flags_take_yes_and_no(text, value):
    from bonemech.io.external_loads import _bool

    n = _node(f"<F><applies>{text}</applies></F>")
    if value is DataError:
        with pytest.raises(DataError, match="<applies>.*expected true or false"):
            _bool(n, "applies", True)
    else:
        assert _bool(n, "applies", not value) is value


@pytest.mark.parametrize("text, value", [("true", True), ("0", False), ("yes", ModelError)])
def test_model_flags_take_opensim_spellings(text, value):
    from bonemech.io.osim import _child_bool

    n = _node(f"<Coordinate><locked>{text}</locked></Coordinate>")
    if value is ModelError:
        with pytest.raises(ModelError, match="<locked>.*expected true or false"):
            _child_bool(n, "locked")
    else:
        assert _child_bool(n, "locked", not value) is value


def test_header_and_cost_and_curve_spellings():
    from bonemech.io.muscle_curves_xml import _xml_value
    from bonemech.io.storage import _parse_bool
    from bonemech.qp.costs import _parse_value

    assert [_parse_bool(v) for v in ("yes", "No", "1", "maybe")] == [True, False, True, None]
    assert [_parse_value(v) for v in ("on", "OFF", "2.5", "abc")] == [True, False, 2.5, "abc"]
    n = _node("<m><ignore_passive_fiber_force>TRUE</ignore_passive_fiber_force></m>").find("ignore_passive_fiber_force")
    assert _xml_value(n, "ignore_passive_fiber_force") is True
    with pytest.raises(ModelError, match="expected true or false"):
        _xml_value(_node("<ignore_passive_fiber_force>1</ignore_passive_fiber_force>"), "ignore_passive_fiber_force")
