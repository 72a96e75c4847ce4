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


def test_the_baseline_is_the_last_reading_noted_before_the_catalog_sum():
    """A bin whose scale read 300 g after the tree's last change there expects 300 g, even
    where its catalog sum says 200 g: an object fell in unseen before that reading, and a
    later arrival is judged against what the scale read, not against the list."""
    s = StateTracker.for_locations(["bin"], {"bin": ["cup"]}, {"cup": 0.2})
    assert s.baseline_kg("bin") == pytest.approx(0.2)
    s.note_reading("bin", 0.3)
    assert s.baseline_kg("bin") == pytest.approx(0.3)
    s.forget_reading("bin")
    assert s.baseline_kg("bin") == pytest.approx(0.2)


def test_unplaced_objects_and_unexplained_arrivals_are_claimed_by_weight_once():
    s = StateTracker.for_locations(["tote", "bin-a", "bin-b"])
    s.note_unplaced(["unknown"], 0.104, "tote", 1.0)
    s.note_unplaced(["cup"], 0.2, "tote", 2.0)
    s.note_unplaced([], 0.5, "tote", 3.0)  # nothing left: nothing to find
    assert s.claim_unplaced(0.3, 0.016) is None  # nothing weighs that
    assert s.claim_unplaced(0.195, 0.016).entries == ("cup",)  # the nearest
    assert s.claim_unplaced(0.195, 0.016) is None  # claimed once
    assert [u.entries for u in s.unplaced] == [("unknown",)]
    s.note_arrival("bin-a", 0.1, 4.0)
    assert s.claim_arrival(0.1, 0.016, besides="bin-a") is None  # a loss of bin-a itself is not what came into it
    assert s.claim_arrival(0.108, 0.016).location == "bin-a" and s.arrivals == []
    with pytest.raises(KeyError):
        s.note_arrival("floor", 0.1)
