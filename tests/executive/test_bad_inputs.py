"""Bad inputs a new user tries: one line naming the problem, exit 2, nothing half-written."""
from __future__ import annotations

import pytest

from executive.cli import main
from executive.config import DEFAULT_DEPLOYMENT

ROOT = DEFAULT_DEPLOYMENT.parents[1]


def fails(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(list(map(str, argv)))
    assert exit_.value.code == 2
    return capsys.readouterr().err


@pytest.fixture
def not_a_dir(tmp_path):
    f = tmp_path / "a-file"
    f.write_text("x")
    return f


@pytest.mark.parametrize("argv, expected", [
    (["run", "--objects", "0"], "--objects: expected a positive integer, got 0"),
    (["run", "--task", "pick", "--order-items", "0"], "--order-items: expected a positive integer, got 0"),
])
def test_counts_that_make_no_task_are_usage_errors(capsys, argv, expected):
    assert expected in fails(capsys, *argv)


def test_output_paths_under_a_file_are_refused_before_anything_is_written(capsys, not_a_dir, tmp_path):
    assert "is not a directory" in fails(capsys, "run", "--runs-dir", not_a_dir / "runs")
    assert "exists and is not a directory" in fails(capsys, "run", "--runs-dir", not_a_dir)
    assert "is a directory, not a file" in fails(capsys, "run", "--html", tmp_path)
    assert "is not a directory" in fails(capsys, "sim", "datagen", "--out", not_a_dir / "data")
    assert "is not a directory" in fails(capsys, "trace", "html", "latest", "-o", not_a_dir / "x.html")
    assert "is not a directory" in fails(capsys, "trace", "export", "latest", "-o", not_a_dir / "x.json")
    assert "exists and is not a directory" in fails(capsys, "eval", "recognition", "--data", tmp_path,
                                                    "--out", not_a_dir)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_a_negative_object_count_in_the_file_names_the_key(capsys, tmp_path):
    text = (ROOT / "deployments" / "sim.toml").read_text().replace("objects = 10 ", "objects = -5 ", 1)
    path = tmp_path / "neg.toml"
    path.write_text(text)
    assert main(["run", "--deployment", str(path), "--runs-dir", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "sim.objects: expected at least 1, got -5" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists()


def test_an_order_larger_than_the_bins_hold_leaves_no_run_directory(capsys, tmp_path):
    runs = tmp_path / "runs"
    code = main(["run", "--deployment", str(ROOT / "deployments" / "sim-pick.toml"), "--task", "pick",
                 "--order-items", "50", "--runs-dir", str(runs), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert "--order-items" in err and "got 50" in err and len(err.strip().splitlines()) == 1
    assert not runs.exists() or list(runs.iterdir()) == []
