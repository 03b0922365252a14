"""Packaging: a correct ament_python package, parameters file in sync, ruff clean."""

import ast
import py_compile
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml
from executables import find_executable

from sc_ros.pipeline.params import PARAMS, validate

ROOT = Path(__file__).resolve().parent.parent


# Third-party modules the package imports -> the rosdep key that provides them.
IMPORT_KEYS = {"numpy": "python3-numpy", "cv2": "python3-opencv", "yaml": "python3-yaml", "tqdm": "python3-tqdm",
               "matplotlib": "python3-matplotlib", "torch": "python3-torch", "rosbags": "python3-rosbags-pip",
               "scipy": "python3-scipy"}
# Imported but not run dependencies (requirements.txt has them; no rosdep key): the optional
# inference engines (a missing one falls back to torch), NNCF for their opt-in int8 precision,
# `sc-ros export`, TrackEval for `sc-ros eval-tracking` only, and the MCAP chunk codecs that
# rosbags itself requires.
NOT_RUN_DEPS = {"onnx", "onnxruntime", "openvino", "nncf", "trackeval", "zstandard", "lz4"}


def _imported_top_level_modules() -> set[str]:
    mods = set()
    for folder in ("sc_ros", "msg_adapters", "launch"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    mods.update(a.name.split(".")[0] for a in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    mods.add(node.module.split(".")[0])
    return mods - set(sys.stdlib_module_names) - {"sc_ros", "msg_adapters"}


def test_package_xml_is_format3_ament_python_and_declares_every_import():
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == "sc_ros"
    deps = {e.text for e in root.findall("exec_depend")}
    for mod in sorted(_imported_top_level_modules() - NOT_RUN_DEPS):
        assert IMPORT_KEYS.get(mod, mod) in deps, f"package.xml: no exec_depend for import {mod!r}"
    for d in ("lifecycle_msgs", "std_msgs", "geometry_msgs", "ros2launch"):  # used through rclpy / ros2 launch
        assert d in deps
    assert "python3-pytest" in {e.text for e in root.findall("test_depend")}
    assert root.find("export/build_type").text == "ament_python"
    assert (ROOT / "resource" / "sc_ros").is_file()


def test_setup_installs_ament_resources_and_entry_points():
    text = (ROOT / "setup.py").read_text()
    for needle in ("share/ament_index/resource_index/packages", "resource/", "package.xml", "launch/*.launch.py",
                   "config", "models/*.pt", "stereo_centernet_node = sc_ros.node.detector_node:main",
                   "sc-ros = sc_ros.cli:main", 'extras_require={"test": ["pytest"]}'):
        assert needle in text
    cfg = (ROOT / "setup.cfg").read_text()
    assert "$base/lib/sc_ros" in cfg  # where ros2 run looks for executables
    # The install (venv bin/, or lib/sc_ros of a colcon install tree) has the executables.
    for name in ("stereo_centernet_node", "stereo_centernet_lifecycle_node", "sc-ros"):
        find_executable(name)


def _requirement_lines(path: Path) -> list[str]:
    return [ln.strip() for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]


def test_system_install_requirements_pin_what_the_venv_pins():
    """requirements-jazzy.txt (README's system-ROS venv) = a subset of requirements.txt, same pins."""
    venv = set(_requirement_lines(ROOT / "requirements.txt"))
    extra = _requirement_lines(ROOT / "requirements-jazzy.txt")
    assert {"torch==2.13.0", "rosbags==0.11.9"} <= set(extra)
    assert [r for r in extra if r not in venv] == []


def test_params_file_matches_declared_parameters():
    doc = yaml.safe_load((ROOT / "config" / "stereo_centernet.yaml").read_text())
    values = doc["/**"]["ros__parameters"]  # any namespace, any node name
    assert set(values) == {p.name for p in PARAMS}
    for p in PARAMS:
        assert values[p.name] == p.default, p.name
        assert validate(p.name, p.default) is None


def test_validation_rejects_with_a_reason():
    assert "must be in" in validate("score_threshold", 1.5)
    assert "one of" in validate("dense_alignment", "sometimes")
    assert "multiple of 32" in validate("input_width", 100)
    assert "device" in validate("device", "tpu")
    assert validate("class_score_thresholds", "Pedestrian=0.15, Cyclist=0.2") is None
    assert "expected CLASS=SCORE" in validate("class_score_thresholds", "Pedestrian")
    assert "Cyclist='high': not a number" in validate("class_score_thresholds", "Cyclist=high")
    assert "must be a score in 0..1" in validate("class_score_thresholds", "Car=2")
    assert validate("track_class_groups", "Pedestrian+Cyclist") is None and validate("track_class_groups", "") is None
    assert "'Pedestrian+': empty class name" in validate("track_class_groups", "Pedestrian+")
    assert "Cyclist in more than one place" in validate("track_class_groups", "Pedestrian+Cyclist,Cyclist+Car")


def test_launch_file_compiles():
    py_compile.compile(str(ROOT / "launch" / "stereo_centernet.launch.py"), doraise=True)


def test_ruff_clean():
    ruff = find_executable("ruff")
    # Committed Python files (in a checkout); work in progress beside them is not judged.
    files = subprocess.run(["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    res = subprocess.run([str(ruff), "check", *(files or ["."])], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:]


def test_readme_starts_with_the_two_commands_and_documents_every_parameter():
    text = (ROOT / "README.md").read_text()
    head = text[:1500]
    assert "make demo" in head and "make test" in head
    for p in PARAMS:
        assert f"`{p.name}`" in text, p.name
