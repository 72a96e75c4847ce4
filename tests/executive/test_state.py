"""The state tracker: contents per location, checked against scale deltas."""
import pytest

from executive.state import UNKNOWN, StateTracker


def tracker():
    return StateTracker.for_locations(["tote", "bin-a", "bin-b"], {"tote": ["cup", "ball", UNKNOWN]},
                                      masses={"cup": 0.2, "ball": 0.05, "box": 0.3})


def test_moves_update_contents_and_unknowns_absorb_novel_items():
    st = tracker()
    st.move("cup", "tote", "bin-a")
    st.move("box", "tote", "bin-b")  # not listed in the tote: one of its unknowns
    assert st.snapshot() == {"tote": ["ball"], "bin-a": ["cup"], "bin-b": ["box"]}
    assert st.where("box") == "bin-b" and st.where("nothing") is None
    assert [c.op for c in st.log] == ["move", "move"]


def test_add_remove_touch_and_errors():
    st = tracker()
    st.add("bin-a", "ball")
    st.remove("tote", "ball")
    st.touch("tote")
    assert st.snapshot()["bin-a"] == ["ball"] and "tote" in st.touched
    with pytest.raises(KeyError, match="is not in 'bin-b'"):
        st.remove("bin-b", "cup")
    with pytest.raises(KeyError, match="unknown location 'shelf'"):
        st.add("shelf", "cup")


def test_scale_deltas_confirm_or_flag_a_change():
    st = tracker()
    ok = st.move("cup", "tote", "bin-a")
    assert st.check(ok, {"tote": -0.198, "bin-a": 0.203}) == []
    double = st.move("ball", "tote", "bin-b")
    found = st.check(double, {"tote": -0.25, "bin-b": 0.25})  # the ball came with something else
    assert {d.location for d in found} == {"tote", "bin-b"}
    assert found[0].error_kg == pytest.approx(-0.2) or found[0].error_kg == pytest.approx(0.2)
    assert st.discrepancies == found
