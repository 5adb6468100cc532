"""The MCAP log: written, read back with the ``mcap`` library (CRCs checked, summary read,
streamed start to end), every message checked against the JSON Schema registered for it,
and the Foxglove types checked field by field against Foxglove's published layout."""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import json
import math
import shutil
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from mcap_core import read_with_mcap_core

from hclt_cli.errors import OutputError
from hclt_cli.io.foxglove import Circle, Polyline
from hclt_cli.io.mcap_log import McapLog, McapSink, record_schema
from hclt_cli.loop.record import COLUMNS, FrameRecord
from hclt_cli.params import HCLTParams

METADATA = {"params": {"beta": "0.8", "f_target": "30.0"}, "profile": {"name": "pc"}}

# Foxglove's published field names (docs.foxglove.dev "Message schemas"; foxglove-sdk
# schemas/jsonschema), as the Image panel reads them.
FOXGLOVE_FIELDS = {
    "foxglove.CompressedImage": {"timestamp", "frame_id", "data", "format"},
    "foxglove.ImageAnnotations": {"circles", "points", "texts"},
    "foxglove.PointsAnnotation": {
        "timestamp", "type", "points", "outline_color", "outline_colors", "fill_color", "thickness",
    },
    "foxglove.CircleAnnotation": {
        "timestamp", "position", "diameter", "thickness", "fill_color", "outline_color",
    },
    "foxglove.TextAnnotation": {
        "timestamp", "position", "text", "font_size", "text_color", "background_color",
    },
    "foxglove.Color": {"r", "g", "b", "a"},
    "foxglove.Point2": {"x", "y"},
    "time": {"sec", "nsec"},
}


# -- a validator for the subset of JSON Schema the log uses ---------------------------------


def validate(value: Any, schema: dict[str, Any], path: str = "$") -> None:
    """Raise AssertionError at the first place ``value`` breaks ``schema``."""
    if "type" in schema:
        kinds = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        assert any(_is(value, k) for k in kinds), f"{path}: {value!r} is not {kinds}"
    if "const" in schema:
        assert value == schema["const"] and not isinstance(value, bool), f"{path}: {value!r} != {schema['const']}"
    if "oneOf" in schema:
        matches = sum(_valid(value, option) for option in schema["oneOf"])
        assert matches == 1, f"{path}: {value!r} matches {matches} of oneOf"
    if "minimum" in schema and _is(value, "number"):
        assert value >= schema["minimum"], f"{path}: {value} < {schema['minimum']}"
    if "maximum" in schema and _is(value, "number"):
        assert value <= schema["maximum"], f"{path}: {value} > {schema['maximum']}"
    if schema.get("contentEncoding") == "base64":
        base64.b64decode(value, validate=True)
    if isinstance(value, dict):
        missing = set(schema.get("required", ())) - set(value)
        assert not missing, f"{path}: missing {sorted(missing)}"
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                validate(value[key], sub, f"{path}.{key}")
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            validate(item, schema["items"], f"{path}[{i}]")


def _is(value: Any, kind: str) -> bool:
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, {"string": str, "boolean": bool, "object": dict, "array": list, "null": type(None)}[kind])


def _valid(value: Any, schema: dict[str, Any]) -> bool:
    try:
        validate(value, schema)
    except AssertionError:
        return False
    return True


def test_the_validator_rejects_what_it_should():
    schema = {"type": "object", "properties": {"n": {"type": "integer", "minimum": 0}}, "required": ["n"]}
    validate({"n": 3}, schema)
    for bad in ({}, {"n": -1}, {"n": 1.5}, {"n": True}, []):
        assert not _valid(bad, schema), bad


# -- writing and reading back -----------------------------------------------------------------


def records(n: int) -> list[FrameRecord]:
    out = []
    for k in range(n):
        lost = k == n - 1
        out.append(
            FrameRecord(
                frame=k, timestamp=12.5 + k / 30, state="LOST" if lost else "NORMAL",
                detector="RD" if k % 3 == 0 else "FD", x=math.nan if lost else 40.0 + k,
                y=math.nan if lost else 30.0, w=math.nan if lost else 50.0, h=math.nan if lost else 40.0,
                q_t=0.9 - 0.1 * k, q_inst=np.float64(0.8), points=np.int64(12), feedforward=np.bool_(True),
                search_cx=65.0, search_cy=50.0, search_w=50.0, search_h=40.0,
            )
        )
    return out


def frame(k: int) -> np.ndarray:
    image = np.full((120, 160, 3), 40 + 10 * k, np.uint8)
    cv2.rectangle(image, (40 + k, 30), (90 + k, 70), (0, 200, 255), -1)
    return image


def write(path: Path, n: int = 5, **kwargs: Any) -> None:
    fan = Polyline([(10, 10), (60, 5), (60, 40)], (0.2, 0.5, 1.0, 0.7), closed=True)
    candidate = Circle((70.0, 55.0), 12.0, (1.0, 0.0, 1.0, 1.0))
    with McapLog(path, metadata=METADATA, **kwargs) as log:
        for k, record in enumerate(records(n)):
            log.log(frame(k), record, [fan, candidate] if k == n - 1 else None)


def read(path: Path) -> tuple[list[tuple[str, str, dict[str, Any], Any]], dict[str, dict[str, str]], Any]:
    """(schema name, topic, decoded message, record) for every message; the metadata;
    the summary. Each message is checked against its registered schema on the way."""
    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        messages = []
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            decoded = json.loads(message.data)
            validate(decoded, json.loads(schema.data))
            messages.append((schema.name, channel.topic, decoded, message))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    with path.open("rb") as f:  # the streaming reader checks every record in order
        streamed = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
    assert streamed == len(messages)
    return messages, metadata, summary


def test_every_message_validates_and_the_file_has_its_summary_and_metadata(tmp_path: Path):
    path = tmp_path / "run.mcap"
    write(path)
    messages, metadata, summary = read(path)
    assert metadata == METADATA
    assert summary is not None and summary.statistics.message_count == 15
    names = {(name, topic) for name, topic, _, _ in messages}
    assert names == {
        ("foxglove.CompressedImage", "/camera/image"),
        ("foxglove.ImageAnnotations", "/hclt/annotations"),
        ("hclt.FrameRecord", "/hclt/state"),
    }
    times = [m.log_time for _, topic, _, m in messages if topic == "/hclt/state"]
    assert times == [round((12.5 + k / 30) * 1e9) for k in range(5)]


def test_images_are_jpeg_of_the_frame_at_the_record_time(tmp_path: Path):
    path = tmp_path / "run.mcap"
    write(path)
    images = [(d, m) for name, _, d, m in read(path)[0] if name == "foxglove.CompressedImage"]
    assert len(images) == 5
    message, raw = images[2]
    assert message["format"] == "jpeg" and message["frame_id"] == "camera"
    assert message["timestamp"] == {"sec": 12, "nsec": round((0.5 + 2 / 30) * 1e9)}
    assert raw.log_time == message["timestamp"]["sec"] * 10**9 + message["timestamp"]["nsec"]
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(message["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (120, 160, 3)
    assert np.abs(decoded.astype(int) - frame(2)).mean() < 3


@pytest.mark.parametrize(("every", "expected"), [(2, 3), (None, 0)])
def test_image_every_n_frames_or_none(tmp_path: Path, every, expected):
    path = tmp_path / "run.mcap"
    write(path, image_every=every)
    messages = read(path)[0]
    assert sum(name == "foxglove.CompressedImage" for name, *_ in messages) == expected
    assert sum(name == "hclt.FrameRecord" for name, *_ in messages) == 5


def test_annotations_draw_box_search_region_state_text_and_extras(tmp_path: Path):
    path = tmp_path / "run.mcap"
    write(path)
    notes = [d for name, _, d, _ in read(path)[0] if name == "foxglove.ImageAnnotations"]
    first, last = notes[0], notes[-1]
    search, box = first["points"]
    assert search["type"] == box["type"] == 2  # LINE_LOOP: closed polygons
    assert [(p["x"], p["y"]) for p in box["points"]] == [(40, 30), (90, 30), (90, 70), (40, 70)]
    assert box["outline_color"]["g"] > box["outline_color"]["r"]  # NORMAL is green
    assert first["texts"][0]["text"] == "NORMAL RD Q_t=0.90"
    # The lost frame has no box, only the search region, the caller's fan and candidate.
    assert [p["type"] for p in last["points"]] == [2, 2]
    assert last["texts"][0]["text"].startswith("LOST")
    assert last["circles"][0]["position"] == {"x": 70.0, "y": 55.0}


def test_the_state_topic_carries_the_whole_record(tmp_path: Path):
    path = tmp_path / "run.mcap"
    write(path)
    states = [d for name, _, d, _ in read(path)[0] if name == "hclt.FrameRecord"]
    assert list(states[0]) == list(COLUMNS)
    assert states[0]["q_inst"] == 0.8 and states[0]["points"] == 12 and states[0]["feedforward"] is True
    assert states[-1]["x"] is None and states[-1]["state"] == "LOST"  # NaN has no JSON form
    schema = record_schema()
    assert set(schema["properties"]) == set(COLUMNS)
    assert schema["properties"]["frame"] == {"type": "integer"}
    assert schema["properties"]["drift_guard"] == {"type": "boolean"}


def test_foxglove_schemas_have_foxglove_names_and_fields(tmp_path: Path):
    path = tmp_path / "run.mcap"
    write(path, n=1)
    with path.open("rb") as f:
        schemas = {s.name: json.loads(s.data) for s in make_reader(f).get_summary().schemas.values()}
    seen: set[str] = set()

    def walk(schema: dict[str, Any]) -> None:
        title = schema.get("title")
        if title in FOXGLOVE_FIELDS and "properties" in schema:
            assert set(schema["properties"]) == FOXGLOVE_FIELDS[title], title
            seen.add(title)
        for sub in schema.get("properties", {}).values():
            walk(sub)
        if "items" in schema:
            walk(schema["items"])

    for name in ("foxglove.CompressedImage", "foxglove.ImageAnnotations"):
        assert schemas[name]["title"] == name
        walk(schemas[name])
    assert seen == set(FOXGLOVE_FIELDS)


def test_a_run_interrupted_mid_way_still_leaves_a_complete_file(tmp_path: Path):
    path = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt):
        with McapLog(path, metadata=METADATA) as log:
            for k, record in enumerate(records(4)):
                log.log(frame(k), record)
                if k == 2:
                    raise KeyboardInterrupt  # Ctrl-C in the middle of the run
    messages, metadata, summary = read(path)
    assert metadata == METADATA
    assert summary.statistics.message_count == len(messages) == 9
    log.close()  # closing again does nothing


def test_an_unwritable_path_is_a_one_line_output_error(tmp_path: Path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("")
    for path in (blocker / "run.mcap", tmp_path):
        with pytest.raises(OutputError, match="cannot write") as err:
            McapLog(path, metadata={})
        assert "\n" not in str(err.value)


def test_the_run_sink_records_parameters_profile_and_source(tmp_path: Path):
    path = tmp_path / "run.mcap"
    params = HCLTParams().with_values({"beta": 0.7})
    with McapSink(path, params=params, profile="rk3588", source="camera 0 (640x480)", image_every=None) as sink:
        for k, record in enumerate(records(2)):
            sink.write(frame(k), record)
    messages, metadata, _ = read(path)
    assert metadata["params"]["quality.beta"] == "0.7"
    assert metadata["params"]["sampler.blur_threshold"] == str(params.sampler.blur_threshold)
    assert metadata["run"]["profile"] == "rk3588" and metadata["run"]["source"] == "camera 0 (640x480)"
    assert len(messages) == 4  # no images: annotations and state for 2 frames


def test_a_source_named_in_another_encoding_is_logged_with_its_bytes_escaped(tmp_path: Path):
    """A folder whose name is not valid UTF-8 (Linux names are bytes) reaches the log as
    text with a surrogate escape, which MCAP's writer refuses: the log keeps the odd byte
    as an escape, and a log that cannot start leaves no half-written file."""
    import os

    name = os.fsdecode(b"folder bad\xffname (5 images)")
    path = tmp_path / "run.mcap"
    with McapSink(path, params=HCLTParams(), profile="pc", source=name, image_every=None) as sink:
        sink.write(frame(0), records(1)[0])
    _, metadata, _ = read(path)
    assert metadata["run"]["source"] == "folder bad\\udcffname (5 images)"

    class Unprintable:
        def __str__(self) -> str:
            raise RuntimeError("no text")

    broken = tmp_path / "broken.mcap"
    with pytest.raises(RuntimeError, match="no text"):
        McapLog(broken, metadata={"run": {"source": Unprintable()}})  # type: ignore[dict-item]
    assert not broken.exists()


def test_chunks_are_closed_by_log_time_not_made_small(tmp_path: Path):
    """The writer keeps an index entry per chunk in memory until the file is finished, so
    a chunk spans up to half a second of log time (what a killed process loses) instead
    of a few frames: 90 frames at 30 FPS, 3 s, are six chunks."""
    from hclt_cli.io.mcap_log import CHUNK_SECONDS

    with McapLog(tmp_path / "run.mcap", metadata=METADATA) as log:
        for k, record in enumerate(records(90)):
            log.log(frame(k % 20), record)
    _, _, summary = read(tmp_path / "run.mcap")
    spans = [(c.message_start_time, c.message_end_time) for c in summary.chunk_indexes]
    assert len(spans) == 6
    assert all(end - start <= CHUNK_SECONDS * 1e9 for start, end in spans)
    assert all(later[0] > earlier[1] for earlier, later in zip(spans, spans[1:], strict=False))


# -- the H.264 stream as foxglove.CompressedVideo -------------------------------------------


def write_video_log(path: Path, n: int, fps: float = 30.0, *, copy_mid_run: Path | None = None) -> None:
    """A log with ``video=True`` fed as ``hclt track`` feeds it: records on this thread,
    the encoder's access units handed over as they come out. ``copy_mid_run`` gets a
    copy of the file as it is on disk after frame 61 (as a SIGKILL would leave it)."""
    from hclt_cli.io.h264 import EncoderSettings, H264Encoder

    encoder = H264Encoder(fps, 160, 120, EncoderSettings())
    with McapLog(path, metadata=METADATA, video=True) as log:
        for k, record in enumerate(records(n)):
            record = dataclasses.replace(record, timestamp=k / fps)
            log.write(frame(k % 20), record)
            for unit in encoder.encode(frame(k % 20), k / fps):
                log.write_video(unit)
            if copy_mid_run is not None and k == 61:
                shutil.copy(path, copy_mid_run)
        for unit in encoder.close():
            log.write_video(unit)


def video_chunks(path: Path) -> list[list[tuple[bool, bytes, int]]]:
    """Each whole chunk's CompressedVideo messages as (keyframe, Annex B bytes, log time),
    read with the streaming reader up to where the file ends (a killed run's file ends in
    the middle of the chunk in progress)."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas, video_channels, chunks = {}, set(), []
    with path.open("rb") as f, contextlib.suppress(EndOfFile):
        for record in StreamReader(f, emit_chunks=True, skip_magic=False).records:
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            units = []
            for item in inner:
                if isinstance(item, Schema):
                    schemas[item.id] = item.name
                elif isinstance(item, Channel) and schemas.get(item.schema_id) == "foxglove.CompressedVideo":
                    video_channels.add(item.id)
                elif isinstance(item, Message) and item.channel_id in video_channels:
                    message = json.loads(item.data)
                    assert message["format"] == "h264" and message["frame_id"] == "camera"
                    stamp = message["timestamp"]
                    assert item.log_time == stamp["sec"] * 10**9 + stamp["nsec"]
                    data = base64.b64decode(message["data"])
                    units.append((7 in nal_types(data), data, item.log_time))
            if isinstance(record, Chunk):
                chunks.append(units)
    return chunks


def nal_types(data: bytes) -> list[int]:
    types, start = [], 0
    while (found := data.find(b"\x00\x00\x01", start)) >= 0:
        types.append(data[found + 3] & 0x1F)
        start = found + 3
    return types


def decode_each(units: list[bytes]) -> int:
    """Decode the messages in order with PyAV, one packet each; every one must give exactly
    one picture (no errors, nothing held back). Returns the pictures decoded."""
    import av

    decoder = av.CodecContext.create("h264", "r")
    pictures = 0
    for data in units:
        got = decoder.decode(av.Packet(data))
        assert len(got) == 1
        pictures += 1
    assert decoder.decode(None) == []
    return pictures


def test_video_mode_logs_the_h264_stream_and_every_chunk_starts_with_a_keyframe(tmp_path: Path):
    path = tmp_path / "run.mcap"
    write_video_log(path, 90)
    messages, _, summary = read(path)  # every message validates against its registered schema
    assert {name for name, *_ in messages} == {"foxglove.CompressedVideo", "foxglove.ImageAnnotations",
                                               "hclt.FrameRecord"}
    assert sum(name == "foxglove.CompressedImage" for name, *_ in messages) == 0
    chunks = [c for c in video_chunks(path) if c]
    assert all(chunk[0][0] for chunk in chunks)  # SPS + keyframe first: any chunk decodes alone
    assert len(chunks) == 90 / 30 / 0.5  # a keyframe (and chunk) every half second
    units = [data for chunk in chunks for _, data, _ in chunk]
    assert decode_each(units) == 90
    for chunk in chunks:
        assert decode_each([data for _, data, _ in chunk]) == len(chunk)
    times = [t for chunk in chunks for _, _, t in chunk]
    states = [m.log_time for _, topic, _, m in messages if topic == "/hclt/state"]
    assert times == states  # each picture at its record's time, as the annotations pair with it


def test_a_video_log_cut_mid_run_decodes_up_to_its_last_whole_chunk(tmp_path: Path):
    """The file as it is on disk after frame 61 of 90 (what SIGKILL leaves): every
    CompressedVideo message of its whole chunks decodes, from the first on, and only the
    chunk in progress is lost: frame 60's keyframe (out of the encoder, which holds one
    frame back, with frame 61) had just closed the chunk before it."""
    write_video_log(tmp_path / "run.mcap", 90, copy_mid_run=tmp_path / "killed.mcap")
    chunks = video_chunks(tmp_path / "killed.mcap")
    units = [data for chunk in chunks for _, data, _ in chunk]
    assert decode_each(units) == len(units) == 60


# -- Foxglove's own reader ------------------------------------------------------------------


def test_foxglove_reads_the_video_log_finished_and_cut_short(tmp_path: Path):
    """``@mcap/core`` (what Foxglove's app opens files with) reads the finished log
    through its summary and chunk index, and the file a kill would leave record by
    record; either way the CompressedVideo messages it hands out decode with PyAV."""
    write_video_log(tmp_path / "run.mcap", 90, copy_mid_run=tmp_path / "killed.mcap")
    finished = read_with_mcap_core(tmp_path / "run.mcap")
    topics = {(m["topic"], m["schema"], m["encoding"]) for m in finished["messages"]}
    assert topics == {("/camera/image", "foxglove.CompressedVideo", "json"),
                      ("/hclt/annotations", "foxglove.ImageAnnotations", "json"),
                      ("/hclt/state", "hclt.FrameRecord", "json")}
    assert len(finished["messages"]) == 3 * 90 and finished["chunks"] >= 6
    video = [m for m in finished["messages"] if m["schema"] == "foxglove.CompressedVideo"]
    assert decode_each([base64.b64decode(m["json"]["data"]) for m in video]) == 90
    cut = read_with_mcap_core(tmp_path / "killed.mcap", streaming=True)
    assert not cut["complete"]
    video = [m for m in cut["messages"] if m["schema"] == "foxglove.CompressedVideo"]
    assert decode_each([base64.b64decode(m["json"]["data"]) for m in video]) == 60


def test_foxglove_reads_the_jpeg_log(tmp_path: Path):
    path = tmp_path / "run.mcap"
    write(path)
    messages = read_with_mcap_core(path)["messages"]
    images = [m for m in messages if m["topic"] == "/camera/image"]
    assert len(messages) == 15 and {m["schema"] for m in images} == {"foxglove.CompressedImage"}
    assert all(m["json"]["format"] == "jpeg" for m in images)


def test_with_video_a_stream_that_stops_still_has_its_records_chunked_by_time(tmp_path: Path):
    """No access unit for longer than the stall limit (an encoder that stopped delivering):
    the records' chunks close by time all the same, so a kill loses a bounded stretch."""
    from hclt_cli.io.mcap_log import VIDEO_STALL_SECONDS

    path = tmp_path / "run.mcap"
    with McapLog(path, metadata=METADATA, video=True) as log:
        for k, record in enumerate(records(150)):  # 5 s at 30 FPS, no video at all
            log.write(frame(k % 20), dataclasses.replace(record, timestamp=k / 30))
    spans = [(c.message_start_time, c.message_end_time) for c in read(path)[2].chunk_indexes]
    assert len(spans) == 3 and all(end - start <= VIDEO_STALL_SECONDS * 1e9 for start, end in spans)
