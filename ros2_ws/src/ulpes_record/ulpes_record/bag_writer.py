"""Write a rosbag2-style bag folder: ``metadata.yaml`` + one ``<folder>_0.mcap`` (no rclpy).

The layout is what rosbag2 (Jazzy, metadata version 9) writes with its MCAP storage plugin, so
rosbags, mcap_ros2, the ``mcap`` CLI and Foxglove read our bags as they read a real one:

* MCAP profile ``ros2``; one schema per type, named ``pkg/msg/Type``, encoding ``ros2msg``, data =
  the complete message definition (:func:`message_definition`);
* one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (YAML);
* chunked, compressed messages (zstd/lz4 inside the MCAP, so metadata.yaml says compression none),
  written by :class:`~ulpes_record.mcap_fast.FastWriter` (mcap-python's writer, its bytes, a
  faster message path);
* run information as MCAP metadata records and attachments (ours; readers ignore what they do not
  know), plus rosbag2's own ``rosbag2`` metadata record at close.

Crash safety: the MCAP is written front to back, each chunk is flushed to the OS when it is
complete, and metadata.yaml is written at open and rewritten atomically (``refresh_metadata``,
``close``). A process killed outright loses the open chunk, the summary and the footer only;
:mod:`ulpes_record.bag_reader` reads such a file linearly.
"""
from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import yaml
from mcap.writer import CompressionType

from . import __version__ as _pkg_version
from .mcap_fast import FastWriter

ROSBAG2_VERSION = 9
STORAGE_ID = "mcap"
DEFINITION_SEPARATOR = "=" * 80
LIBRARY = f"ulpes_record/{_pkg_version} (mcap-python)"
ROS_DISTRO = "jazzy"
# rmw's "infinite" duration as rosbag2 writes it into offered_qos_profiles.
DURATION_INFINITE = {"sec": 9223372036, "nsec": 854775807}
DEFAULT_CHUNK_SIZE = 1 << 20
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}

_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
# Same rule as rosbag2's LocalMessageDefinitionSource: the first word of a line is a field type.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")


class BagExistsError(FileExistsError):
    """The output folder already holds a bag (metadata.yaml or an .mcap file)."""


class DefinitionNotFoundError(LookupError):
    """No .msg file for a type in any ``share/<pkg>/msg`` of AMENT_PREFIX_PATH."""


def full_type_name(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3:
        return type_name
    raise ValueError(f"not a ROS message type name: {type_name!r}")


def _prefixes(search_paths: Sequence[str | Path] | None) -> list[Path]:
    if search_paths is not None:
        return [Path(p) for p in search_paths]
    return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def interface_file(type_name: str, suffix: str = ".msg",
                   search_paths: Sequence[str | Path] | None = None) -> Path:
    """``share/<pkg>/<msg>/<Type><suffix>`` of the first prefix that has it (ament index layout)."""
    pkg, ns, name = full_type_name(type_name).split("/")
    for prefix in _prefixes(search_paths):
        path = prefix / "share" / pkg / ns / (name + suffix)
        if path.is_file():
            return path
    raise DefinitionNotFoundError(
        f"no {ns}/{name}{suffix} of package {pkg!r} under AMENT_PREFIX_PATH "
        f"(is the workspace sourced?)")


def message_definition(type_name: str, search_paths: Sequence[str | Path] | None = None) -> str:
    """The complete ``ros2msg`` definition, exactly as rosbag2 builds it.

    The type's .msg text, then for every nested type (depth first, dependencies of each type in
    sorted order, each type once) a newline, a line of 80 '=', ``MSG: pkg/Type`` and its text."""
    seen: set[str] = set()

    def text_with_dependencies(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"message definition of {type_name} nests too deep")
        text = interface_file(name, ".msg", search_paths).read_text()
        package = name.split("/")[0]
        deps = set()
        for match in _FIELD_TYPE.finditer(text):
            field_type = match.group(1)
            if field_type in _PRIMITIVES:
                continue
            deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                text += "\n" + DEFINITION_SEPARATOR + "\nMSG: " + dep + "\n"
                text += text_with_dependencies(dep, depth - 1)
        return text

    return text_with_dependencies(type_name, 50)


def type_description_hash(type_name: str, search_paths: Sequence[str | Path] | None = None) -> str:
    """The RIHS01 type hash from rosidl's ``<Type>.json`` (what rosbag2 stores), or ''."""
    try:
        path = interface_file(type_name, ".json", search_paths)
        info = json.loads(path.read_text())
    except (DefinitionNotFoundError, OSError, ValueError):
        return ""
    wanted = full_type_name(type_name)
    for entry in info.get("type_hashes", []):
        if entry.get("type_name") == wanted:
            return entry.get("hash_string", "")
    return ""


def qos_profile_dict(*, history: str = "keep_last", depth: int = 10, reliability: str = "reliable",
                     durability: str = "volatile", deadline: Mapping | None = None,
                     lifespan: Mapping | None = None, liveliness: str = "automatic",
                     liveliness_lease_duration: Mapping | None = None,
                     avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile in rosbag2's metadata-version-9 form (enum names in lower case)."""
    return {
        "history": history, "depth": int(depth), "reliability": reliability,
        "durability": durability, "deadline": dict(deadline or DURATION_INFINITE),
        "lifespan": dict(lifespan or DURATION_INFINITE), "liveliness": liveliness,
        "liveliness_lease_duration": dict(liveliness_lease_duration or DURATION_INFINITE),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Sequence[Mapping]) -> str:
    """The channel metadata string ``offered_qos_profiles``: a YAML list ('' when empty)."""
    if not profiles:
        return ""
    return yaml.safe_dump([dict(p) for p in profiles], default_flow_style=False,
                          sort_keys=False).strip()


def bag_file_name(folder: Path) -> str:
    return f"{folder.name}_0.mcap"


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class _Topic:
    __slots__ = ("name", "type_name", "channel_id", "qos", "count", "type_hash")

    def __init__(self, name, type_name, channel_id, qos, type_hash):
        self.name, self.type_name, self.channel_id = name, type_name, channel_id
        self.qos, self.type_hash, self.count = list(qos), type_hash, 0


class BagWriter:
    """One bag folder being written. Not thread-safe: call it from one thread.

    >>> bag = BagWriter("runs/x")                       # doctest: +SKIP
    >>> ch = bag.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    >>> bag.write(ch, log_time_ns, cdr_bytes)
    >>> bag.close()
    """

    def __init__(self, folder: str | Path, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd", library: str = LIBRARY,
                 search_paths: Sequence[str | Path] | None = None):
        self.folder = Path(folder)
        if self.folder.exists():
            if not self.folder.is_dir():
                raise BagExistsError(f"{self.folder} exists and is not a folder")
            if (self.folder / "metadata.yaml").exists() or any(self.folder.glob("*.mcap")):
                raise BagExistsError(f"{self.folder} already contains a bag")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.folder / bag_file_name(self.folder)
        self._search_paths = search_paths
        self._file = open(self.mcap_path, "wb")
        self._writer = FastWriter(self._file, chunk_size=chunk_size,
                              compression=COMPRESSIONS[compression])
        self._writer.start(profile="ros2", library=library)
        self._file.flush()
        self._schemas: dict[str, int] = {}
        self._topics: dict[int, _Topic] = {}
        self._custom_data: dict[str, str] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._closed = False
        self.refresh_metadata()

    # --- content -------------------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, offered_qos_profiles: Sequence[Mapping] = (),
                  definition: str | None = None) -> int:
        """Register a topic (schema once per type); returns the channel id for :meth:`write`."""
        type_name = full_type_name(type_name)
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = definition if definition is not None else message_definition(
                type_name, self._search_paths)
            schema_id = self._writer.register_schema(type_name, "ros2msg", text.encode())
            self._schemas[type_name] = schema_id
        channel_id = self._writer.register_channel(
            topic, "cdr", schema_id,
            {"offered_qos_profiles": qos_profiles_yaml(offered_qos_profiles)})
        self._topics[channel_id] = _Topic(topic, type_name, channel_id, offered_qos_profiles,
                                          type_description_hash(type_name, self._search_paths))
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, data: bytes,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message."""
        topic = self._topics[channel_id]
        topic.count += 1
        self._writer.add_message(channel_id, log_time_ns, data,
                                 log_time_ns if publish_time_ns is None else publish_time_ns,
                                 sequence=topic.count)
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        if self._end_ns is None or log_time_ns > self._end_ns:
            self._end_ns = log_time_ns

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (string -> string), written where the file is now."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._file.flush()

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream",
                       log_time_ns: int = 0, create_time_ns: int = 0) -> None:
        self._writer.add_attachment(create_time_ns, log_time_ns, name, media_type, data)
        self._file.flush()

    def set_custom_data(self, data: Mapping[str, str]) -> None:
        """rosbag2's ``custom_data`` (metadata.yaml): string -> string."""
        self._custom_data.update({str(k): str(v) for k, v in data.items()})

    # --- state ---------------------------------------------------------------------------------
    @property
    def message_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for t in self._topics.values():
            counts[t.name] = counts.get(t.name, 0) + t.count
        return counts

    def flush(self) -> None:
        """Hand everything buffered in Python to the OS (completed chunks survive a SIGKILL)."""
        self._file.flush()

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping of metadata.yaml, as of now."""
        start = self._start_ns or 0
        duration = (self._end_ns - start) if self._end_ns is not None else 0
        total = sum(t.count for t in self._topics.values())
        name = self.mcap_path.name
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": STORAGE_ID,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type_name,
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": [dict(q) for q in t.qos],
                                    "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in self._topics.values()],
            # Chunks are compressed inside the MCAP file; rosbag2 says "" for no file compression.
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": dict(self._custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }

    def _metadata_text(self) -> str:
        return yaml.safe_dump({"rosbag2_bagfile_information": self.metadata()},
                              default_flow_style=False, sort_keys=False)

    def refresh_metadata(self) -> None:
        """(Re)write metadata.yaml atomically, so the folder is a bag even if we die later."""
        _write_atomic(self.folder / "metadata.yaml", self._metadata_text())

    def close(self) -> None:
        """Finish the MCAP (last chunk, summary, footer) and write the final metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        info = yaml.safe_dump(self.metadata(), default_flow_style=False, sort_keys=False)
        # rosbag2's MCAP plugin stores the bag's metadata in the file too.
        self._writer.add_metadata("rosbag2", {"serialized_metadata": info})
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self.refresh_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_messages(folder: str | Path, messages: Iterable[tuple[str, str, int, bytes]], *,
                   run_metadata: Mapping[str, Mapping[str, str]] | None = None,
                   attachments: Iterable[tuple[str, bytes, str]] = (),
                   qos: Mapping[str, Sequence[Mapping]] | None = None, **writer_args) -> Path:
    """Write a whole bag from ``(topic, type, log_time_ns, cdr)`` tuples (tests, conversions)."""
    channels: dict[str, int] = {}
    with BagWriter(folder, **writer_args) as bag:
        for name, data in (run_metadata or {}).items():
            bag.add_metadata(name, data)
        for name, data, media_type in attachments:
            bag.add_attachment(name, data, media_type)
        for topic, type_name, log_time, data in messages:
            if topic not in channels:
                channels[topic] = bag.add_topic(topic, type_name, (qos or {}).get(topic, ()))
            bag.write(channels[topic], log_time, data)
    return Path(folder)


__all__ = ["BagWriter", "BagExistsError", "DefinitionNotFoundError", "message_definition",
           "type_description_hash", "qos_profile_dict", "qos_profiles_yaml", "full_type_name",
           "interface_file", "write_messages"]
