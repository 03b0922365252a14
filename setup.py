"""ament_python package sc_ros (also pip-installable into a plain venv)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "sc_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["sc_ros", "sc_ros.*", "msg_adapters", "msg_adapters.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/config", [f for f in glob("config/*") if not f.endswith("/train")]),
        ("share/" + package_name + "/config/train", glob("config/train/*.yaml")),
        # The shipped model: sc_ros.pipeline.resources finds it here through the ament index.
        ("share/" + package_name + "/models", glob("models/*.pt") + ["models/README.md"]),
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest (not the unittest fallback) only when pytest is a test extra.
    extras_require={"test": ["pytest"]},
    zip_safe=False,
    maintainer="sc_ros developers",
    maintainer_email="dev@sc-ros.invalid",
    description="Stereo CenterNet: anchor-free stereo 3D object detection for ROS 2.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "stereo_centernet_node = sc_ros.node.detector_node:main",
            "stereo_centernet_lifecycle_node = sc_ros.node.detector_node:lifecycle_main",
            "sc-ros = sc_ros.cli:main",
        ],
    },
)
