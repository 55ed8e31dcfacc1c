"""MCAP recording of a run, read back with the mcap reader and decoded with Foxglove's
official protobuf schemas (``foxglove-schemas-protobuf``), independent of the SDK that wrote it.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from importlib import import_module
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from episodes import FirstTimeRun
from google.protobuf import descriptor_pb2, descriptor_pool, unknown_fields
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from mcap.reader import make_reader
from three_holes import THREE_HOLES

import bt_insert
from bt_insert.config import Config, with_overrides
from bt_insert.recording import SENSOR_FRAME, TOPICS
from bt_insert.status import read_log


def test_a_recorded_run_holds_every_topic_at_its_rate(first_time_run: FirstTimeRun) -> None:
    recorded = first_time_run
    with recorded.mcap.open("rb") as stream:
        reader = make_reader(stream)
        counts: Counter[str] = Counter()
        trees, wrench_times = [], []
        for _schema, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            if channel.topic == "/tree":
                trees.append(json.loads(message.data))
            if channel.topic == "/ft/wrench":
                wrench_times.append(json.loads(message.data)["clock_s"])
    assert set(counts) == set(TOPICS)
    assert dict(counts) == recorded.recorder.counts
    # One tree message per log line, identical to the rebuilt log.
    assert trees == read_log(recorded.out / "ticks.jsonl")
    # Poses every control cycle; the wrench at the sensor's rate, without gaps.
    assert counts["/tool/commanded"] == recorded.cycles
    assert counts["/tool/measured"] == counts["/tf"] >= recorded.cycles
    assert counts["/tf_static"] == 1
    # Every sample the driver decoded (its history outlasts a tick), in order.
    assert len(wrench_times) == recorded.samples
    assert wrench_times == sorted(wrench_times)
    # Frames: the overview plus two views per candidate, each with its calibration.
    holes = len(recorded.result.ground_truth["hole_names"])
    assert counts["/camera/image"] == counts["/camera/calibration"] == 1 + 2 * holes
    assert counts["/holes"] == 2  # detection, then ranking


def _official(schema_name: str) -> Any:
    """Foxglove's own generated class for a ``foxglove.X`` schema name."""
    name = schema_name.removeprefix("foxglove.")
    return getattr(import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


def _embedded(schema_name: str, data: bytes) -> Descriptor:
    """The message descriptor an MCAP schema record carries (a FileDescriptorSet)."""
    files = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:
        pool.Add(proto)
    return pool.FindMessageTypeByName(schema_name)


def _shape(descriptor: Descriptor, seen: frozenset[str] = frozenset()) -> Any:
    """Field names, numbers, types and nested shapes of a message, for comparison."""
    fields = []
    for field in descriptor.fields:
        nested = None
        if field.type == FieldDescriptor.TYPE_MESSAGE and field.message_type.full_name not in seen:
            nested = _shape(field.message_type, seen | {descriptor.full_name})
        fields.append((field.name, field.number, field.type, nested))
    return descriptor.full_name, sorted(fields, key=lambda f: f[1])


def _no_unknown_fields(message: Any) -> bool:
    if len(unknown_fields.UnknownFieldSet(message)):
        return False
    for field, value in message.ListFields():
        if field.type != FieldDescriptor.TYPE_MESSAGE:
            continue
        items = value if field.is_repeated else [value]
        if not all(_no_unknown_fields(item) for item in items):
            return False
    return True


def _matrix(translation: Any, rotation: Any) -> np.ndarray:
    """The 4x4 transform of a Foxglove translation and unit quaternion."""
    x, y, z, w = rotation.x, rotation.y, rotation.z, rotation.w
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = (translation.x, translation.y, translation.z)
    return T


def _decode_all(path: Path) -> tuple[dict[str, tuple[str, str]], dict[str, list[Any]], Any]:
    """Every message of the file decoded: protobuf with the official classes, JSON checked
    against the channel's own JSON schema. Returns schemas, messages by topic, the reader's
    metadata and attachments."""
    schemas: dict[str, tuple[str, str]] = {}
    messages: dict[str, list[Any]] = defaultdict(list)
    checked: set[str] = set()
    validators: dict[bytes, Any] = {}
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for schema, channel, record in reader.iter_messages():
            assert schema is not None
            schemas[channel.topic] = (schema.name, channel.message_encoding)
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf"
                official = _official(schema.name)
                if schema.name not in checked:
                    # The schema the file carries is Foxglove's, field for field.
                    assert _shape(_embedded(schema.name, schema.data)) == _shape(
                        official.DESCRIPTOR
                    ), schema.name
                    checked.add(schema.name)
                decoded = official.FromString(record.data)
                assert _no_unknown_fields(decoded), channel.topic
            else:
                assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
                decoded = json.loads(record.data)
                if schema.data not in validators:
                    # As jsonschema.validate does on every call: the schema itself is
                    # checked, then the validator its $schema names is built, once here.
                    document = json.loads(schema.data)
                    validator_class = jsonschema.validators.validator_for(document)
                    validator_class.check_schema(document)
                    validators[schema.data] = validator_class(document)
                validators[schema.data].validate(decoded)
            messages[channel.topic].append((record.log_time, decoded))
        stream.seek(0)
        reader = make_reader(stream)
        extras = list(reader.iter_metadata()), list(reader.iter_attachments())
    return schemas, messages, extras


Decoded = tuple[dict[str, tuple[str, str]], dict[str, list[Any]], Any]


@pytest.fixture(scope="module")
def decoded(first_time_run: FirstTimeRun) -> Decoded:
    """The recording of the shared episode, every message decoded and checked once."""
    return _decode_all(first_time_run.mcap)


def test_every_channel_decodes_with_the_official_schemas_in_metres(
    first_time_run: FirstTimeRun, decoded: Decoded
) -> None:
    recorded = first_time_run
    schemas, messages, _extras = decoded
    assert schemas == {
        "/tree": ("bt_insert.TreeSnapshot", "json"),
        "/ft/wrench": ("bt_insert.WrenchStamped", "json"),
        "/tool/commanded": ("foxglove.PoseInFrame", "protobuf"),
        "/tool/measured": ("foxglove.PoseInFrame", "protobuf"),
        "/tf": ("foxglove.FrameTransform", "protobuf"),
        "/tf_static": ("foxglove.FrameTransforms", "protobuf"),
        "/camera/image": ("foxglove.CompressedImage", "protobuf"),
        "/camera/calibration": ("foxglove.CameraCalibration", "protobuf"),
        "/holes": ("foxglove.SceneUpdate", "protobuf"),
    }
    # The frame tree: each child has one parent, every frame used reaches the world.
    parents: dict[str, set[str]] = defaultdict(set)
    ((_time, static),) = messages["/tf_static"]
    for transform in [*static.transforms, *(m for _t, m in messages["/tf"])]:
        parents[transform.child_frame_id].add(transform.parent_frame_id)
    assert dict(parents) == {"tool": {"world"}, "camera": {"tool"}, SENSOR_FRAME: {"tool"}}
    used = {
        m.frame_id for topic in ("/tool/commanded", "/tool/measured") for _t, m in messages[topic]
    }
    used |= {
        m.frame_id
        for topic in ("/camera/image", "/camera/calibration")
        for _t, m in messages[topic]
    }
    used |= {e.frame_id for _t, m in messages["/holes"] for e in m.entities}
    used |= {m["frame_id"] for _t, m in messages["/ft/wrench"]}
    assert used == {"world", "camera", SENSOR_FRAME}
    # Static transforms in metres: the hand-eye translation, the sensor on the tool.
    mounts = {t.child_frame_id: _matrix(t.translation, t.rotation) for t in static.transforms}
    expected_camera = recorded.T_tool_camera.copy()
    expected_camera[:3, 3] *= 1e-3
    np.testing.assert_allclose(mounts["camera"], expected_camera, atol=1e-9)
    np.testing.assert_allclose(mounts[SENSOR_FRAME], np.eye(4), atol=1e-12)
    # The chain world -> tool -> camera at the overview capture is where the executive
    # believed the camera was (mm there, metres here).
    start = min(t for t, _m in messages["/tf"])
    capture_ns = start + round(recorded.overview_time_s * 1e9)
    tool = [m for t, m in messages["/tf"] if t <= capture_ns][-1]
    camera = _matrix(tool.translation, tool.rotation) @ mounts["camera"]
    np.testing.assert_allclose(camera[:3, 3] * 1e3, recorded.overview_camera_pose[:3, 3], atol=0.05)
    np.testing.assert_allclose(camera[:3, :3], recorded.overview_camera_pose[:3, :3], atol=1e-6)
    # Commanded and measured poses are in metres, like the transforms.
    for (_t, pose), (_u, transform) in zip(
        messages["/tool/measured"], messages["/tf"], strict=True
    ):
        position = pose.pose.position
        assert (position.x, position.y, position.z) == (
            transform.translation.x,
            transform.translation.y,
            transform.translation.z,
        )
    commanded = np.array(
        [
            (m.pose.position.x, m.pose.position.y, m.pose.position.z)
            for _t, m in messages["/tool/commanded"]
        ]
    )
    measured = np.array(
        [
            (m.pose.position.x, m.pose.position.y, m.pose.position.z)
            for _t, m in messages["/tool/measured"]
        ]
    )
    # Both stay within the reach of the cell's arm (about a metre), and agree within a few
    # millimetres: a pose left in millimetres would be 1000 times too far.
    assert np.abs(commanded).max() < 1.5 and np.abs(measured).max() < 1.5
    assert np.linalg.norm(commanded[-1] - measured[-1]) < 0.005
    # Hole markers in metres, where detection put them.
    _t, last_holes = messages["/holes"][-1]
    for entity in last_holes.entities:
        index = int(entity.id.removeprefix("hole-"))
        p = entity.cubes[0].pose.position
        np.testing.assert_allclose(
            np.array([p.x, p.y, p.z]) * 1e3, recorded.hole_centres_mm[index], atol=1e-6
        )
    # The wrench: stamped with its log time, in N (the contact press reads Fz < -1 N).
    for log_time, wrench in messages["/ft/wrench"]:
        assert wrench["timestamp"]["sec"] * 1_000_000_000 + wrench["timestamp"]["nsec"] == log_time
    assert min(w["force"]["z"] for _t, w in messages["/ft/wrench"]) < -1.0


def test_metadata_and_the_summary_attachment_describe_the_run(
    first_time_run: FirstTimeRun, decoded: Decoded
) -> None:
    recorded = first_time_run
    _schemas, _messages, (metadata, attachments) = decoded
    records = {record.name: record.metadata for record in metadata}
    assert set(records) == {"configuration", "run", "outcome"}
    rebuilt = with_overrides(
        Config(), {key: json.loads(value) for key, value in records["configuration"].items()}
    )
    assert rebuilt == recorded.config
    assert records["run"] == {
        "version": bt_insert.__version__,
        "cell": "sim",
        "tree": "Insert",
        "scene": THREE_HOLES,
        "peg": "hdmi",
        "seed": "1",
    }
    result = recorded.result
    assert records["outcome"]["outcome"] == result.outcome.label
    assert records["outcome"]["exit_code"] == str(int(result.outcome))
    assert records["outcome"]["attempts"] == str(len(result.attempts))
    assert records["outcome"]["reason"] == result.reason
    (attachment,) = attachments
    assert (attachment.name, attachment.media_type) == ("summary.json", "application/json")
    assert attachment.data == (recorded.out / "summary.json").read_bytes()
    assert json.loads(attachment.data)["outcome"] == result.outcome.label
