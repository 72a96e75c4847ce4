"""The dependency rule of docs/architecture.md, checked on the source itself."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"executive", "trees", "perception", "hal", "sim"}

# package (or sub-package) -> the pickfirst packages it may import
ALLOWED = {
    "perception": set(),
    "sim": set(),
    "hal": {"hal"},
    "hal.backends": {"hal", "sim"},
    "trees": {"hal", "perception"},
    "executive": {"trees", "hal", "perception"},
    # the `pickfirst sim ...` tools (data generation) drive the simulator itself: the one
    # executive module allowed to import sim (docs/architecture.md)
    "executive.commands.sim": {"trees", "hal", "perception", "sim"},
    # the physical column of `pickfirst eval affordances`: rebuilds test scenes, tries picks
    "executive.physical_trials": {"perception", "sim"},
}


def imported_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            if top in OURS:
                found.add(top)
    return found


def owner(path: Path) -> str:
    rel = path.relative_to(ROOT).parts
    if rel[:2] == ("hal", "backends"):
        return "hal.backends"
    if rel == ("executive", "commands", "sim.py"):
        return "executive.commands.sim"
    if rel == ("executive", "physical_trials.py"):
        return "executive.physical_trials"
    return rel[0]


@pytest.mark.parametrize("package", sorted(OURS))
def test_package_imports_only_what_the_rule_allows(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        own = owner(path)
        allowed = ALLOWED[own] | {own.split(".")[0]}
        for dep in imported_packages(path) - allowed:
            bad.append(f"{path.relative_to(ROOT)} imports {dep}")
    assert not bad, "dependency rule broken:\n" + "\n".join(bad)
