"""Deployment files: a bad one is one clear line naming file, key and expectation."""
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from executive.config import DEFAULT_DEPLOYMENT, ConfigError, load_deployment
from hal import registry

SIM = DEFAULT_DEPLOYMENT.read_text()
ARM_BACKENDS = ", ".join(registry.available("arm"))


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def edit(old: str, new: str) -> str:
    assert old in SIM, old
    return SIM.replace(old, new, 1)


def test_default_deployment_loads():
    dep = load_deployment(DEFAULT_DEPLOYMENT)
    assert dep.name == "sim"
    assert dep.run.clock == "sim"
    assert {d.role for d in dep.devices.values()} >= {"arm", "suction", "camera", "scale", "catalog"}
    assert dep.locations["tote"].kind == "source"
    assert dep.locations["tote"].cameras == ["tote_cam_0", "tote_cam_1"]
    assert dep.sections["sim"]["objects"] == 10
    assert dep.safety.max_speed == 1.0 and dep.safety.workspaces[0].name == "cell"


@pytest.mark.parametrize("text, key, expected", [
    (edit('[devices.arm]\nrole = "arm"\nbackend = "sim"', '[devices.arm]\nrole = "arm"\nbackend = "abb9"'),
     "devices.arm.backend", f"unknown backend 'abb9' for role 'arm' (expected one of: {ARM_BACKENDS})"),
    (edit('camera = "tote-0"\n', ''), "devices.tote_cam_0.camera", "missing; expected a string"),
    (edit('objects = 10', 'objects = "ten"'), "sim.objects", "expected an integer, got 'ten'"),
    (edit('max_speed = 1.0 ', 'max_speed = -1.0 '), "safety.max_speed", "expected a positive number"),
    (edit('size = [0.6, 0.4]', 'size = [0.6]'), "locations.tote.size", "expected an array of 2 numbers"),
    (edit('role = "arm"', 'role = "robot"'), "devices.arm.role", "expected one of"),
    (edit('scale = "tote_scale"', 'scale = "nope"'), "locations.tote.scale",
     "names device 'nope', which is not declared under [devices]"),
    (edit('cameras = ["recognition_cam", "recognition_cam_1"', 'cameras = ["tote_scale", "recognition_cam_1"'), "recognition.cameras",
     "device 'tote_scale' has role 'scale', expected 'camera'"),
    (edit('[run]', '[run]\nspeeed = 3'), "run.speeed", "unknown key"),
    (edit('camera = "tote-0"', 'camera = "tote-0"\nfps = 30'), "devices.tote_cam_0.fps",
     "unknown option; this backend takes: camera"),
    (edit('kind = "source"', 'kind = "storage"'), "locations", "exactly one location with kind = 'source'"),
    (SIM + '\n[bogus]\nx = 1\n', "bogus", "unknown key"),
])
def test_bad_deployments_name_file_key_and_expectation(tmp_path, text, key, expected):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_deployment(path)
    err = info.value
    assert err.key == key
    assert expected in err.expected
    assert str(err).startswith(f"{path}: {key}: ")
    assert "\n" not in str(err)


def test_missing_section_and_unreadable_files(tmp_path):
    raw = tomllib.loads(SIM)
    del raw["safety"]
    with pytest.raises(ConfigError, match=r"safety: missing; expected a table"):
        load_deployment(write(tmp_path, SIM.split("[safety]")[0] + "[locations" + SIM.split("[locations", 1)[1]))
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_deployment(write(tmp_path, "[deployment\nname="))
    with pytest.raises(ConfigError, match="cannot read the file"):
        load_deployment(tmp_path / "absent.toml")


def test_cli_bad_deployment_exits_2_with_one_line_and_starts_nothing(tmp_path):
    path = write(tmp_path, edit('backend = "sim"\nspeed = 1.0', 'backend = "warp"\nspeed = 1.0'))
    runs = tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "run", "--deployment", str(path),
                           "--runs-dir", str(runs)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert lines == [f"pickfirst: {path}: devices.arm.backend: unknown backend 'warp' for role 'arm' "
                     f"(expected one of: {ARM_BACKENDS})"]
    assert not runs.exists()


def test_planner_heuristics_are_configurable_and_checked(tmp_path):
    dep = load_deployment(write(tmp_path, edit("[planner]", "[planner]\ngamma_after_more_than_3 = 0.1")))
    assert dep.planner.gamma_after_more_than_3 == 0.1 and dep.planner.suction_first_s == 180.0
    with pytest.raises(ConfigError, match=r"planner.suction_first_s: expected a number, got 'soon'"):
        load_deployment(write(tmp_path, edit("[planner]", '[planner]\nsuction_first_s = "soon"')))
    with pytest.raises(ConfigError, match=r"planner.alternatives: expected an integer"):
        load_deployment(write(tmp_path, edit("alternatives = 3", "alternatives = 2.5")))


def test_perception_margins_may_be_zero_other_settings_must_be_positive(tmp_path):
    zero = "\n[perception]\nfinger_margin = 0.0\nlip_margin_px = 0\nfloor_grasp_height = 0.0\n"
    dep = load_deployment(write(tmp_path, SIM + zero))
    assert (dep.perception.finger_margin, dep.perception.lip_margin_px, dep.perception.floor_grasp_height) == (0, 0, 0)
    assert load_deployment(write(tmp_path, SIM)).perception.finger_margin == 0.004
    with pytest.raises(ConfigError, match=r"perception.finger_margin: expected a number >= 0, got -0.001"):
        load_deployment(write(tmp_path, SIM + "\n[perception]\nfinger_margin = -0.001\n"))
    with pytest.raises(ConfigError, match=r"perception.empty_cells: expected a positive number, got 0"):
        load_deployment(write(tmp_path, SIM + "\n[perception]\nempty_cells = 0\n"))


def test_faults_are_declared_per_device_and_checked(tmp_path):
    faults = ('\n[[faults]]\ndevice = "tote_cam_0"\noperation = "capture"\nerror = "disconnected"\nevery = 10\n'
              '\n[[faults]]\ndevice = "arm"\noperation = "guarded_move"\nerror = "fault"\nat = [3]\n')
    dep = load_deployment(write(tmp_path, SIM + faults))
    assert [(f.device, f.operation, f.error, f.every, f.at) for f in dep.faults] == [
        ("tote_cam_0", "capture", "disconnected", 10, ()), ("arm", "guarded_move", "fault", 0, (3,))]
    bad = [
        (faults.replace('"capture"', '"teleport"'), "faults[0].operation", "RGBDCamera has no operation 'teleport'"),
        (faults.replace('"disconnected"', '"melt"'), "faults[0].error", "expected one of"),
        (faults.replace('device = "arm"', 'device = "robot"'), "faults[1].device", "not declared"),
        (faults.replace("every = 10\n", ""), "faults[0]", "expected every = N or at = [...]"),
    ]
    for text, key, expected in bad:
        with pytest.raises(ConfigError) as info:
            load_deployment(write(tmp_path, SIM + text))
        assert info.value.key == key and expected in info.value.expected


def test_recognizer_and_its_model_file(tmp_path):
    from executive.config import SHIPPED_RECOGNITION_MODEL, PerceptionConfig
    from perception.recognition_training import METHODS

    # The config lists the methods itself (parsing a deployment must not import torch); they must agree.
    assert PerceptionConfig.CHOICES["recognizer"] == ("colour",) + METHODS

    dep = load_deployment(write(tmp_path, SIM + '\n[perception]\nrecognizer = "colour"\n'))
    assert dep.perception.recognizer == "colour"
    with pytest.raises(ConfigError, match=r"perception.recognizer: expected one of 'colour', .*'two-stage', got 'cnn'"):
        load_deployment(write(tmp_path, SIM + '\n[perception]\nrecognizer = "cnn"\n'))
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "mine.pt").write_bytes(b"x")
    dep = load_deployment(write(tmp_path, SIM + '\n[perception]\nrecognizer = "n-net"\nrecognition_model = "models/mine.pt"\n'))
    assert dep.perception.recognition_model == str(tmp_path / "models" / "mine.pt")  # beside the deployment file
    with pytest.raises(ConfigError, match=r"perception.recognition_model: no model file at .*missing.pt"):
        load_deployment(write(tmp_path, SIM + '\n[perception]\nrecognizer = "n-net"\nrecognition_model = "missing.pt"\n'))
    with pytest.raises(ConfigError, match=r"perception.recognition_model: recognizer 'n-net' needs a model file"):
        load_deployment(write(tmp_path, SIM + '\n[perception]\nrecognizer = "n-net"\n'))
    dep = load_deployment(write(tmp_path, SIM + '\n[perception]\nrecognizer = "two-stage"\n'))
    assert dep.perception.recognition_model == str(SHIPPED_RECOGNITION_MODEL)  # the model in the package


def test_affordance_methods_and_their_model_files(tmp_path):
    from executive.config import SHIPPED_AFFORDANCE_MODELS

    dep = load_deployment(write(tmp_path, SIM))
    assert (dep.perception.suction, dep.perception.grasp, dep.perception.device) == ("baseline", "baseline", "cpu")
    (tmp_path / "nets").mkdir()
    for name in ("s.pt", "g.pt"):
        (tmp_path / "nets" / name).write_bytes(b"x")
    dep = load_deployment(write(tmp_path, SIM + '\n[perception]\nsuction = "fcn"\nsuction_model = "nets/s.pt"\n'
                                                'grasp = "fcn"\ngrasp_model = "nets/g.pt"\ndevice = "cuda:1"\n'))
    assert dep.perception.suction_model == str(tmp_path / "nets" / "s.pt")  # beside the deployment file
    assert dep.perception.grasp_model == str(tmp_path / "nets" / "g.pt") and dep.perception.device == "cuda:1"
    bad = {
        'suction = "cnn"\n': r"perception.suction: expected one of 'baseline', 'fcn', got 'cnn'",
        'grasp = "fcn"\ngrasp_model = "missing.pt"\n': r"perception.grasp_model: no model file at .*missing.pt "
                                                      r"\(pickfirst train affordances --kind grasp",
        'suction_model = "nets/s.pt"\n': r"perception.suction_model: a model file, but suction = 'baseline' does not use one",
        'device = "gpu"\n': r"perception.device: expected 'cpu', 'cuda' or 'cuda:N', got 'gpu'",
    }
    for text, message in bad.items():
        with pytest.raises(ConfigError, match=message):
            load_deployment(write(tmp_path, SIM + "\n[perception]\n" + text))
    for kind, shipped in SHIPPED_AFFORDANCE_MODELS.items():  # "" = the model shipped in the package, if any
        text = SIM + f'\n[perception]\n{kind} = "fcn"\n'
        if shipped.is_file():
            assert getattr(load_deployment(write(tmp_path, text)).perception, f"{kind}_model") == str(shipped)
        else:
            with pytest.raises(ConfigError, match=rf"perception.{kind}_model: no model file at .*{kind}-fcn.pt"):
                load_deployment(write(tmp_path, text))


def test_the_trees_thresholds_are_a_policy_section_and_checked(tmp_path):
    assert load_deployment(DEFAULT_DEPLOYMENT).policy.presentations == 2  # the defaults without a section
    dep = load_deployment(write(tmp_path, SIM + "\n[policy]\npresentations = 3\nback_in_source_g = 35.0\n"))
    assert dep.policy.presentations == 3 and dep.policy.back_in_source_g == 35.0
    with pytest.raises(ConfigError, match="policy.bogus"):
        load_deployment(write(tmp_path, SIM + "\n[policy]\nbogus = 1\n"))
    with pytest.raises(ConfigError, match="policy.ambiguous_confidence"):
        load_deployment(write(tmp_path, SIM + "\n[policy]\nambiguous_confidence = -0.5\n"))


def test_the_tick_period_is_a_positive_run_setting(tmp_path):
    assert load_deployment(DEFAULT_DEPLOYMENT).run.tick_s == 0.05
    assert load_deployment(write(tmp_path, edit("max_attempts = 60", "max_attempts = 60\ntick_s = 0.1"))).run.tick_s == 0.1
    with pytest.raises(ConfigError, match="run.tick_s"):
        load_deployment(write(tmp_path, edit("max_attempts = 60", "max_attempts = 60\ntick_s = 0")))


def test_motion_settings_are_a_section_with_the_sims_values_as_defaults(tmp_path):
    from trees.context import MotionSettings

    assert load_deployment(DEFAULT_DEPLOYMENT).motion == MotionSettings()
    dep = load_deployment(write(tmp_path, SIM + "\n[motion]\nsafe_z = 0.4\napproach_speed = 0.1\nflush_clearance = 0\n"))
    assert (dep.motion.safe_z, dep.motion.approach_speed, dep.motion.flush_clearance) == (0.4, 0.1, 0.0)
    with pytest.raises(ConfigError, match="motion.safe_z"):
        load_deployment(write(tmp_path, SIM + "\n[motion]\nsafe_z = -0.4\n"))
    # a speed above the envelope's limit would be refused at every such motion: refused at load
    with pytest.raises(ConfigError, match=r"motion.place_speed: at most safety.max_speed \(1.0 m/s\), got 1.5 m/s"):
        load_deployment(write(tmp_path, SIM + "\n[motion]\nplace_speed = 1.5\n"))
    # the jaws' opening is the gripper's stroke, not a setting
    with pytest.raises(ConfigError, match="motion.jaw_stroke: unknown key"):
        load_deployment(write(tmp_path, SIM + "\n[motion]\njaw_stroke = 0.11\n"))
    with pytest.raises(ConfigError, match="motion.max_opening: unknown key"):
        load_deployment(write(tmp_path, SIM + "\n[motion]\nmax_opening = 0.11\n"))


TOOLS = '''
[tools.suction]
device = "suction"
tcp = [0.0, 0.0, 0.32, 0.0, 0.0, 0.0, 1.0]
mass = 0.9
extent = [0.05, 0.05, 0.3]

[tools.gripper]
device = "gripper"
change_at = [0.4, 0.0, 0.45]
'''


def test_tools_name_the_device_they_carry_and_are_checked(tmp_path):
    dep = load_deployment(write(tmp_path, SIM + TOOLS))
    cup, jaws = dep.tools
    assert (cup.name, cup.device, cup.tcp.position, cup.mass, cup.extent) == \
        ("suction", "suction", (0.0, 0.0, 0.32), 0.9, (0.05, 0.05, 0.3))
    assert (jaws.name, jaws.tcp.position, jaws.extent, jaws.change_at) == ("gripper", (0.0, 0.0, 0.0), None,
                                                                             (0.4, 0.0, 0.45))
    for bad, key, expected in [
        (TOOLS.replace('device = "gripper"', 'device = "jaws"'), "tools.gripper.device", "names device 'jaws'"),
        (TOOLS.replace('device = "gripper"', 'device = "tote_scale"'), "tools.gripper.device",
         "expected 'suction' or 'gripper'"),
        (TOOLS.replace("extent = [0.05, 0.05, 0.3]", "extent = [0.05, 0.0, 0.3]"), "tools.suction.extent",
         "positive"),
        (TOOLS.replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.0, 0.0]"), "tools.suction.tcp", "unit quaternion"),
        (TOOLS.replace('device = "gripper"', 'device = "suction"'), "tools", "carried by more than one tool"),
        (TOOLS + "colour = 1\n", "tools.gripper.colour", "unknown key"),
    ]:
        with pytest.raises(ConfigError, match=key) as info:
            load_deployment(write(tmp_path, SIM + bad))
        assert expected in str(info.value)


def test_a_sim_arm_refuses_a_tool_it_does_not_carry(tmp_path):
    from executive.cell_builder import build_cell

    dep = load_deployment(write(tmp_path, SIM + TOOLS.replace("[tools.gripper]", "[tools.probe]")))
    with pytest.raises(ConfigError, match="tools: .*the sim arm carries the tools \\['suction', 'gripper'\\]"):
        build_cell(dep, {"objects": 0})


def test_keep_out_boxes_tilt_and_protective_stop_in_the_safety_section(tmp_path):
    text = edit("max_speed = 1.0", 'max_speed = 1.0\nmax_tilt_deg = 80\nprotective_stop = "auto-resume"')
    text += "\n[[safety.keep_out]]\nname = \"mast\"\nmin = [0.5, 0.5, 0.0]\nmax = [0.6, 0.6, 1.0]\n"
    safety = load_deployment(write(tmp_path, text)).safety
    assert safety.max_tilt_deg == 80 and safety.protective_stop == "auto-resume"
    assert [(b.name, b.min, b.max) for b in safety.keep_out] == [("mast", (0.5, 0.5, 0.0), (0.6, 0.6, 1.0))]
    assert load_deployment(DEFAULT_DEPLOYMENT).safety.protective_stop == "latch"
    with pytest.raises(ConfigError, match="safety.protective_stop"):
        load_deployment(write(tmp_path, edit("max_speed = 1.0", 'max_speed = 1.0\nprotective_stop = "ignore"')))
    with pytest.raises(ConfigError, match=r"safety.keep_out\[0\]"):
        load_deployment(write(tmp_path, SIM + "\n[[safety.keep_out]]\nmin = [1, 0, 0]\nmax = [0, 1, 1]\n"))
