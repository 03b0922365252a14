"""Shipped files (the model, config/) are found from a checkout, through the ament index, or
under ``SC_ROS_MODEL``; a missing model says how to point at one."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from node_harness import NodeProcess, node_env

from sc_ros.node.ros_env import localhost_env
from sc_ros.pipeline import resources
from sc_ros.pipeline.resources import DEFAULT_MODEL, ModelNotFoundError, default_model_path

ROOT = Path(__file__).resolve().parent.parent


def fake_prefix(root: Path, model_bytes: bytes = b"not a real checkpoint") -> Path:
    """An install prefix as colcon lays it out: the ament index marker and share/sc_ros/models/."""
    (root / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (root / "share" / "ament_index" / "resource_index" / "packages" / "sc_ros").write_text("")
    (root / "share" / "sc_ros" / "models").mkdir(parents=True)
    (root / "share" / "sc_ros" / "models" / DEFAULT_MODEL).write_bytes(model_bytes)
    return root


def test_checkout_model_and_profile_come_from_the_source_tree(monkeypatch):
    monkeypatch.delenv("SC_ROS_MODEL", raising=False)
    assert default_model_path() == ROOT / "models" / DEFAULT_MODEL
    assert localhost_env()["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(ROOT / "config" / "fastdds_localhost_shm.xml")


def test_sc_ros_model_overrides_and_a_missing_one_says_how_to_point_at_a_model(monkeypatch, tmp_path):
    mine = tmp_path / "mine.pt"
    mine.write_bytes(b"x")
    monkeypatch.setenv("SC_ROS_MODEL", str(mine))
    assert default_model_path() == mine
    monkeypatch.setenv("SC_ROS_MODEL", str(tmp_path / "gone.pt"))
    with pytest.raises(ModelNotFoundError, match="gone.pt: checkpoint not found") as e:
        default_model_path()
    assert "model_path" in str(e.value) and "SC_ROS_MODEL" in str(e.value)


def test_ament_index_prefixes_follow_the_checkout(monkeypatch, tmp_path):
    prefix = fake_prefix(tmp_path / "install" / "sc_ros")
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{prefix}:{sys.prefix}")
    dirs = resources.search_dirs()
    assert dirs[0] == ROOT and dirs[1] == prefix / "share" / "sc_ros"


def _copy_modules(dst: Path) -> Path:
    """The sc_ros Python package alone (no package.xml, no models/): not a checkout."""
    shutil.copytree(ROOT / "sc_ros", dst / "sc_ros", ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def _resolve_in_child(pythonpath: Path, ament_prefix_path: str) -> subprocess.CompletedProcess:
    # -S: no site-packages, so ament_index_python is absent and the AMENT_PREFIX_PATH walk runs.
    code = "from sc_ros.pipeline.resources import default_model_path as d; print(d())"
    env = {"PYTHONPATH": str(pythonpath), "AMENT_PREFIX_PATH": ament_prefix_path, "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-S", "-c", code], env=env, capture_output=True, text=True, timeout=60,
                          cwd=pythonpath)


def test_installed_modules_find_the_model_by_walking_ament_prefix_path(tmp_path):
    mods = _copy_modules(tmp_path / "site")
    prefix = fake_prefix(tmp_path / "install" / "sc_ros")
    res = _resolve_in_child(mods, f"{tmp_path / 'elsewhere'}:{prefix}")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == str(prefix / "share" / "sc_ros" / "models" / DEFAULT_MODEL)


def test_no_model_anywhere_names_the_places_and_the_remedies(tmp_path):
    mods = _copy_modules(tmp_path / "site")
    res = _resolve_in_child(mods, str(tmp_path / "empty_prefix"))
    assert res.returncode != 0
    last = res.stderr.strip().splitlines()[-1]
    assert "ModelNotFoundError" in last and DEFAULT_MODEL in last, res.stderr
    assert "model_path" in last and "SC_ROS_MODEL" in last and "--checkpoint" in last


def test_node_with_a_missing_model_exits_1_and_names_the_remedies(tmp_path):
    env = node_env()
    env["SC_ROS_MODEL"] = str(tmp_path / "gone.pt")
    node = NodeProcess(env, {})
    rc = node.proc.wait(timeout=60)
    out = node.output()
    assert rc == 1 and "gone.pt" in out and "model_path" in out and "SC_ROS_MODEL" in out, out[-2000:]
