"""Files the package ships (``models/``, ``config/``), found from a checkout or an install tree.

``setup.py`` installs them under ``<prefix>/share/sc_ros/``; a source checkout (the editable
venv install, or a colcon ``--symlink-install`` whose modules link back into ``src/``) has
them at the repository root. :func:`package_file` looks, in order:

1. in the source checkout the running modules come from (a directory with ``package.xml``);
2. in the package's share directory through the ament index: ``ament_index_python`` where it
   imports, and the walk it does (each ``AMENT_PREFIX_PATH`` entry with the package's marker in
   ``share/ament_index/resource_index/packages/``) done here, for interpreters without it;
3. under the prefix these modules are installed in (``<prefix>/lib/pythonX.Y/site-packages``),
   so a plain install tree works even with only ``PYTHONPATH`` set;
4. under ``sys.prefix`` (a non-editable pip install into a venv puts data files there).

No ROS import beyond the optional ament index; nothing here loads torch.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "sc_ros"
DEFAULT_MODEL = "stereo_centernet_r18_synth.pt"
MODEL_ENV = "SC_ROS_MODEL"

_HERE = Path(__file__).resolve()  # resolved: a symlink install leads back to the checkout


class ModelNotFoundError(FileNotFoundError):
    """No checkpoint where one was expected; the message says how to point at one."""


def _source_root() -> Path | None:
    root = _HERE.parents[2]
    return root if (root / "package.xml").is_file() and (root / PACKAGE).is_dir() else None


def _ament_share_dirs() -> list[Path]:
    """``share/sc_ros`` of every prefix on ``AMENT_PREFIX_PATH`` that registers the package
    (the ament index's first hit first)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        get_package_share_directory = None
    dirs: list[Path] = []
    if get_package_share_directory is not None:
        try:
            dirs.append(Path(get_package_share_directory(PACKAGE)))
        except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset
            pass
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix and (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file():
            dirs.append(Path(prefix) / "share" / PACKAGE)
    return dirs


def _install_prefix() -> Path | None:
    # <prefix>/lib/pythonX.Y/site-packages/sc_ros/pipeline/resources.py
    site = _HERE.parents[2]
    if site.name in ("site-packages", "dist-packages") and site.parent.parent.name in ("lib", "local"):
        return site.parents[2]
    return None


def search_dirs() -> list[Path]:
    """Where shipped files are looked for, in order (see the module docstring); duplicates dropped."""
    dirs: list[Path] = []
    root = _source_root()
    if root is not None:
        dirs.append(root)
    dirs += _ament_share_dirs()
    prefix = _install_prefix()
    if prefix is not None:
        dirs.append(prefix / "share" / PACKAGE)
    dirs.append(Path(sys.prefix) / "share" / PACKAGE)
    seen, out = set(), []
    for d in dirs:
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


def package_file(*parts: str) -> Path | None:
    """The first existing ``<dir>/<parts...>`` over :func:`search_dirs`, else None.

    ``package_file("config", "fastdds_localhost_shm.xml")``."""
    for d in search_dirs():
        p = d.joinpath(*parts)
        if p.exists():
            return p
    return None


def default_model_path() -> Path:
    """The checkpoint used when none is given: ``$SC_ROS_MODEL`` if set, else the model the
    package ships (``models/stereo_centernet_r18_synth.pt``, see :func:`package_file`).

    Raises :class:`ModelNotFoundError` naming the places searched and how to point at a model
    (the node's ``model_path`` parameter, a CLI's ``--checkpoint``, ``SC_ROS_MODEL``)."""
    hint = (f"point at a checkpoint with the node's model_path parameter (ros2 run ... --ros-args "
            f"-p model_path:=/path/to/model.pt, or the params file), --checkpoint for the sc-ros tools, "
            f"or the {MODEL_ENV} environment variable")
    env = os.environ.get(MODEL_ENV)
    if env:
        path = Path(env).expanduser()
        if not path.is_file():
            raise ModelNotFoundError(f"{MODEL_ENV}={env}: checkpoint not found; {hint}")
        return path
    found = package_file("models", DEFAULT_MODEL)
    if found is None or not found.is_file():
        where = ", ".join(str(d / "models") for d in search_dirs())
        raise ModelNotFoundError(f"shipped model {DEFAULT_MODEL} not found (looked in {where}); {hint}")
    return found
