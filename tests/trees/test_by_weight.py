"""What a weight loss is, in tracker entries: the fewest objects whose masses add up to it."""
import pytest

from trees.by_weight import UNKNOWN, entries_by_weight

MASSES = {"socks": 0.356, "foil": 0.39, "cup": 0.2, "mug": 0.35, "binder": 0.36, "eraser": 0.1, "spoons": 0.1}


def left(listed, lost_kg, pool=(), tolerance_kg=0.008):
    return entries_by_weight(listed, MASSES, list(pool), lost_kg, tolerance_kg)


def test_one_named_object_that_weighs_the_loss_is_it():
    assert left(["binder", "cup"], 0.361) == ["binder"]


def test_two_named_objects_whose_masses_add_up_to_the_loss_are_both_taken():
    assert left(["socks", "foil", "cup"], 0.744) == ["foil", "socks"]


def test_the_fewest_objects_that_fit_are_preferred():
    """200 g: the cup, not the eraser and the spoons (100 g each) together."""
    assert left(["cup", "eraser", "spoons"], 0.2) == ["cup"]


def test_unidentified_entries_count_as_many_objects_as_the_loss_needs():
    """A stow's tote lists only how many it holds: 746 g is two objects of the catalog
    items the tracker has nowhere else (no one of them weighs that)."""
    pool = [MASSES[n] for n in ("socks", "foil", "cup", "eraser")]
    assert left([UNKNOWN] * 4, 0.746, pool) == [UNKNOWN, UNKNOWN]
    assert left([UNKNOWN] * 4, 0.2, pool) == [UNKNOWN]
    assert left([UNKNOWN] * 4, 0.946, pool) == [UNKNOWN] * 3  # socks, foil and cup


def test_a_named_and_an_unidentified_object_can_leave_together():
    assert left(["binder", UNKNOWN], 0.56, [0.2]) == ["binder", UNKNOWN]


@pytest.mark.parametrize("listed, expected", [
    (["mug", "binder"], []),  # 355 g: the mug or the binder, and no unidentified entry to take instead
    (["mug", "binder", UNKNOWN], [UNKNOWN]),  # then the count is right and no name is wrongly taken
])
def test_ambiguous_names_are_not_guessed(listed, expected):
    assert left(listed, 0.355) == expected


def test_a_loss_nothing_listed_weighs_takes_one_unidentified_entry_if_there_is_one():
    assert left(["cup", UNKNOWN], 0.05) == [UNKNOWN]
    assert left(["cup"], 0.05) == []


def test_several_ways_of_several_objects_are_counted_with_unidentified_entries_not_guessed_names():
    """400 g is two of the 200 g cups, or a cup and an unidentified 200 g object: two
    entries leave, as unidentified ones, no cup's name guessed. Where the location lists
    too few unidentified entries the count falls short instead (a cup and the
    unidentified object, or the binder and a 40 g one: only the unidentified entry is sure
    to be one of them)."""
    masses = {"cup_a": 0.2, "cup_b": 0.2}
    assert entries_by_weight(["cup_a", "cup_b", UNKNOWN, UNKNOWN], masses, [0.2], 0.4, 0.008) == [UNKNOWN, UNKNOWN]
    assert entries_by_weight(["cup_a", "binder", UNKNOWN], {"cup_a": 0.2, "binder": 0.36}, [0.2, 0.04], 0.4,
                             0.008) == [UNKNOWN]
