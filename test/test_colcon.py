"""The package as a ROS user builds it: ``colcon build`` of a workspace clone, plain and
``--symlink-install``, then the installed node run from the install tree.

colcon comes from PyPI (pinned in requirements.txt); the venv's ROS wheels stand in for
/opt/ros/jazzy (the underlay on ``AMENT_PREFIX_PATH``). The install environment is the one
``source install/setup.bash`` gives (it is sourced for real, in bash). The executables are
resolved as ``ros2 run sc_ros <exe>`` does: ``<package prefix>/lib/sc_ros/<exe>`` with the
prefix from the ament index. The nodes run with the default ``model_path`` (the model the
install tree carries in ``share/sc_ros/models``) and a working directory outside the source.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from node_harness import Client, NodeProcess, stereo_frame

from sc_ros.node.ros_env import localhost_env
from sc_ros.pipeline.resources import DEFAULT_MODEL

ROOT = Path(__file__).resolve().parent.parent
# What `colcon test` runs below: pytest on a few files (one starts nodes from the install tree).
COLCON_TEST_FILES = ["test/test_package.py", "test/test_params_file.py", "test/test_geometry_box3d.py"]
_SKIP_DIRS = {".git", ".venv", "build", "install", "log", "out", "runs", "__pycache__", ".pytest_cache"}


def clone_source(dst: Path) -> None:
    """The tracked files (as they are in the working tree) into ``dst``, like a clone of this
    checkout with its uncommitted edits; outside a git checkout, the tree minus build outputs."""
    res = subprocess.run(["git", "ls-files", "-z", "--cached"], cwd=ROOT, capture_output=True, timeout=60)
    if res.returncode == 0 and res.stdout:
        for rel in res.stdout.decode().split("\0"):
            src = ROOT / rel
            if rel and src.is_file():
                (dst / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst / rel)
    else:
        shutil.copytree(ROOT, dst, ignore=lambda d, names: [n for n in names if n in _SKIP_DIRS])


def colcon(ws: Path, env: dict, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    # `python -m colcon`, as the README has it: the venv's interpreter runs setup.py and pytest.
    res = subprocess.run([sys.executable, "-m", "colcon", *args], cwd=ws, env=env, capture_output=True, text=True,
                         timeout=timeout)
    assert res.returncode == 0, f"colcon {' '.join(args)}:\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}"
    return res


def underlay_env(ws: Path) -> dict:
    """The shell a ROS user builds in: the venv's ROS (standing in for /opt/ros/jazzy) sourced,
    colcon on PATH, nothing of this checkout on PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("COLCON", "PYTEST", "AMENT_", "ROS_"))}
    env.pop("PYTHONPATH", None)
    env["AMENT_PREFIX_PATH"] = sys.prefix
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", os.defpath)
    env["COLCON_HOME"] = str(ws / ".colcon_home")  # no user defaults or mixins
    return env


def sourced_env(ws: Path, base: dict) -> dict:
    """``source install/setup.bash`` in bash, the resulting environment."""
    res = subprocess.run(["bash", "-c", "source install/setup.bash >/dev/null && env -0"], cwd=ws, env=base,
                         capture_output=True, timeout=60)
    assert res.returncode == 0, res.stderr.decode()[-2000:]
    return dict(kv.split("=", 1) for kv in res.stdout.decode().split("\0") if "=" in kv)


def ros2_run_executable(env: dict, package: str, exe: str, monkeypatch) -> Path:
    """Where ``ros2 run <package> <exe>`` finds the executable: the ament index's package prefix."""
    from ament_index_python.packages import get_package_prefix

    with monkeypatch.context() as m:
        m.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
        path = Path(get_package_prefix(package)) / "lib" / package / exe
    assert path.is_file() and os.access(path, os.X_OK), path
    return path


@pytest.fixture(scope="module", params=["plain", "symlink"])
def workspace(request, tmp_path_factory):
    """(workspace, install environment, mode) after ``colcon build [--symlink-install]``."""
    ws = tmp_path_factory.mktemp(f"ws_{request.param}")
    clone_source(ws / "src" / "sc_ros")
    base = underlay_env(ws)
    colcon(ws, base, "build", "--packages-select", "sc_ros", *(["--symlink-install"] * (request.param == "symlink")))
    return ws, sourced_env(ws, base), request.param


def test_install_tree_carries_the_model_and_the_config(workspace):
    ws, env, mode = workspace
    share = ws / "install" / "sc_ros" / "share" / "sc_ros"
    assert (share / "models" / DEFAULT_MODEL).is_file() and (share / "config" / "stereo_centernet.yaml").is_file()
    code = ("import sc_ros.pipeline.resources as r, sc_ros.node.ros_env as e; "
            "print(r.__file__); print(r.default_model_path()); print(e.shm_profile_path())")
    elsewhere = ws / "elsewhere"  # nothing importable from the working directory
    elsewhere.mkdir(exist_ok=True)
    res = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    module, model, profile = (Path(line) for line in res.stdout.split())
    if mode == "plain":  # installed copies, found through the ament index
        assert module.is_relative_to(ws / "install"), module
        assert model == share / "models" / DEFAULT_MODEL and profile == share / "config" / profile.name
    else:  # the modules link back into src/: the checkout's files
        src = ws / "src" / "sc_ros"
        assert module.resolve().is_relative_to(src), module
        assert model == src / "models" / DEFAULT_MODEL and profile == src / "config" / profile.name


def test_installed_node_runs_from_the_install_tree(workspace, monkeypatch):
    ws, env, _ = workspace
    exe = ros2_run_executable(env, "sc_ros", "stereo_centernet_node", monkeypatch)
    node_env = localhost_env(base=env)
    node = NodeProcess(node_env, {})  # default model_path: the model in share/sc_ros/models
    assert Path(node.proc.args[0]) == exe
    client = Client(node_env)
    try:
        def publishing() -> bool:
            return any(i.node_name == "stereo_centernet"
                       for i in client.node.get_publishers_info_by_topic("/detections_3d"))

        assert client.spin_until(lambda: publishing() or node.proc.poll() is not None, 90), node.output()[-3000:]
        assert publishing(), node.output()[-3000:]
        assert client.wait_connected(30), node.output()[-3000:]
        client.publish(stereo_frame(1))
        assert client.spin_until(lambda: client.det3d, 60), node.output()[-3000:]
        assert "model loaded" in node.output()
    finally:
        client.close()
        out = node.stop()
    assert node.proc.returncode == 0, out[-3000:]


@pytest.mark.parametrize("workspace", ["plain"], indirect=True)  # its lookups are the plain node's (time)
def test_installed_lifecycle_node_configures_and_activates(workspace, monkeypatch):
    from lifecycle_msgs.msg import Transition

    ws, env, _ = workspace
    exe = ros2_run_executable(env, "sc_ros", "stereo_centernet_lifecycle_node", monkeypatch)
    node_env = localhost_env(base=env)
    node = NodeProcess(node_env, {}, flavour="lifecycle")
    assert Path(node.proc.args[0]) == exe
    client = Client(node_env)
    try:
        assert client.spin_until(lambda: "stereo_centernet" in client.node.get_node_names(), 60), node.output()
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_CONFIGURE), node.output()[-3000:]
        assert "model loaded" in node.output()
        assert client.lifecycle("/stereo_centernet", Transition.TRANSITION_ACTIVATE), node.output()[-3000:]
        assert client.spin_until(lambda: client.node.get_publishers_info_by_topic("/detections_3d"), 30)
    finally:
        client.close()
        out = node.stop()
    assert node.proc.returncode == 0, out[-3000:]


@pytest.mark.parametrize("workspace", ["plain"], indirect=True)  # one build is enough (time)
def test_colcon_test_runs_the_pytest_suite(workspace):
    """``colcon test`` runs pytest (not the unittest fallback) and reports every collected test."""
    ws, env, _ = workspace
    expected = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", *COLCON_TEST_FILES],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
    n_expected = sum(1 for line in expected.stdout.splitlines() if "::" in line)
    assert n_expected > 15
    env = localhost_env(base=env)
    colcon(ws, env, "test", "--packages-select", "sc_ros", "--pytest-args", *COLCON_TEST_FILES, timeout=400)
    suite = ET.parse(ws / "build" / "sc_ros" / "pytest.xml").getroot()
    suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
    names = [c.get("name") for c in suite.iter("testcase")]
    assert "pytest.missing_result" not in names
    assert (int(suite.get("tests")), int(suite.get("failures")), int(suite.get("errors"))) == (n_expected, 0, 0)
    result = colcon(ws, env, "test-result", "--all")
    assert f"{n_expected} tests, 0 errors, 0 failures" in result.stdout, result.stdout
