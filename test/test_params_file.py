"""The shipped parameters file (``/**:`` key) applies to a node under any namespace, and
``sc-ros bag process --params`` reads the same file."""

from pathlib import Path

import yaml
from node_harness import Client, NodeProcess, make_checkpoint, node_env

from sc_ros.bag.tools import BagSettings, apply_params_file

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "config" / "stereo_centernet.yaml"


def edited_copy(path: Path, **changes) -> Path:
    """The shipped file with ``changes`` applied to every ``ros__parameters`` block it has."""
    doc = yaml.safe_load(SHIPPED.read_text())
    for block in doc.values():
        block["ros__parameters"].update(changes)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def get_parameters(client: Client, node_name: str, names: list[str]) -> dict:
    """Parameter values of ``node_name`` read over DDS (rcl_interfaces/srv/GetParameters)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    cli = client.node.create_client(GetParameters, f"{node_name}/get_parameters")
    assert cli.wait_for_service(timeout_sec=60.0), f"{node_name}/get_parameters not offered"
    fut = cli.call_async(GetParameters.Request(names=names))
    assert client.spin_until(fut.done, 20.0)
    return {n: parameter_value_to_python(v) for n, v in zip(names, fut.result().values, strict=True)}


def test_shipped_file_applies_under_a_namespace(tmp_path):
    ckpt = make_checkpoint(tmp_path / "random.pt")
    params = edited_copy(tmp_path / "params.yaml", score_threshold=0.9, model_path=str(ckpt), max_detections=7)
    env = node_env()
    node = NodeProcess(env, {}, extra_args=["-r", "__ns:=/stereo", "--params-file", str(params)])
    client = Client(env)
    try:
        got = get_parameters(client, "/stereo/stereo_centernet", ["score_threshold", "max_detections",
                                                                  "dense_alignment"])
        assert got == {"score_threshold": 0.9, "max_detections": 7, "dense_alignment": "screened"}, node.output()
        # The topics moved with the namespace.
        assert client.spin_until(lambda: "/stereo/detections_3d" in dict(client.node.get_topic_names_and_types()),
                                 30.0), node.output()[-2000:]
    finally:
        client.close()
        out = node.stop()
    assert node.proc.returncode == 0, out[-2000:]


def test_bag_process_reads_the_shipped_file(tmp_path):
    params = edited_copy(tmp_path / "params.yaml", score_threshold=0.9, approximate_sync=True)
    s = apply_params_file(BagSettings(topics={}), str(params))
    assert s.detector_options["score_threshold"] == 0.9 and s.approximate_sync is True
    assert apply_params_file(BagSettings(topics={}), str(SHIPPED)).detector_options["score_threshold"] == 0.25
