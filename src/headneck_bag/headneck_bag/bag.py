"""rosbag2-compatible MCAP bag directories: writer, reader, repair (ROS-free core).

A bag is a DIRECTORY holding ``metadata.yaml`` (rosbag2 version 9) and ``<name>_0.mcap``, what
``ros2 bag record -s mcap`` writes on ROS 2 Jazzy (see docs/references.md, "ROS conventions
followed"). Inside the MCAP: profile ``ros2``, one schema per type (encoding ``ros2msg``: the
root .msg text, then each nested type after a line of 80 '=' and ``MSG: pkg/Type``), channels
with message encoding ``cdr`` and metadata ``offered_qos_profiles`` (YAML) and
``topic_type_hash`` (RIHS01), messages with ``log_time`` = receive time and ``publish_time`` =
header stamp (ns). A ``rosbag2`` metadata record carries the serialized metadata, as rosbag2's
MCAP plugin writes it.

Crash safety: messages are grouped in chunks; :meth:`BagWriter.flush` closes the open chunk and
hands it to the OS, so after a SIGKILL the file is readable up to the last flushed chunk.
:func:`repair_bag` then rebuilds a complete MCAP (summary, indexes) and ``metadata.yaml``.

Message definitions and type hashes come from the installed interface packages
(``share/<pkg>/msg/<Type>.msg`` and ``.json``) found through the ament index; message classes
(only needed by callers that deserialize) through importlib.

Longer than ~400 lines because it is one thing: the rosbag2 MCAP format as written (message
definitions and type hashes, the writer, metadata.yaml, repair of a killed recording); the
reader is :mod:`headneck_common.bag_reader`.
"""

from dataclasses import dataclass, field
import importlib
import json
import os
from pathlib import Path
import re
import struct
from typing import (
    Any, Dict, List, Mapping, Optional, Sequence, Tuple)

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer
import yaml

from headneck_common.bag_reader import (  # noqa: F401 (re-exported: the one bag reader)
    BagError, BagMessage, MCAP_MAGIC, mcap_files, METADATA_FILE, read_decoded, read_messages,
    read_metadata, scan_mcap)

METADATA_VERSION = 9
"""rosbag2 Jazzy metadata version (docs/references.md)."""
ROS_DISTRO = 'jazzy'
SEPARATOR = '=' * 80
"""Separator between nested definitions in a ros2msg schema (docs/references.md)."""
DURATION_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
"""rosbag2's spelling of an infinite QoS duration (RMW_DURATION_INFINITE)."""

_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
_COMPRESSION = {'none': CompressionType.NONE, 'lz4': CompressionType.LZ4}


# ---------------------------------------------------------------------------------------------
# Message types
# ---------------------------------------------------------------------------------------------

def split_type(type_name: str) -> Tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type'); BagError for anything else."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg' and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise BagError(f'type {type_name!r}: expected pkg/msg/Type')


def full_type(type_name: str) -> str:
    """Normalize to 'pkg/msg/Type'."""
    pkg, name = split_type(type_name)
    return f'{pkg}/msg/{name}'


def _msg_share_file(type_name: str, suffix: str) -> Path:
    pkg, name = split_type(type_name)
    try:
        share = Path(get_package_share_directory(pkg))
    except PackageNotFoundError as exc:
        raise BagError(f'type {type_name!r}: package {pkg!r} is not installed') from exc
    path = share / 'msg' / f'{name}{suffix}'
    if not path.is_file():
        raise BagError(f'type {type_name!r}: {path} not found')
    return path


def _field_types(pkg: str, text: str) -> List[str]:
    """Non-primitive field types ('pkg/Type') of a .msg text, in order.

    Constants ('int32 X=1') and defaults have primitive types only, so every line whose base
    type is not primitive is a nested-type field.
    """
    out = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        base = re.sub(r'\[.*\]$', '', line.split()[0]).split('<=', 1)[0]
        if base in _PRIMITIVES:
            continue
        if base == 'Header':
            out.append('std_msgs/Header')
        elif '/' in base:
            p, n = split_type(base)
            out.append(f'{p}/{n}')
        else:
            out.append(f'{pkg}/{base}')
    return out


def message_definition(type_name: str) -> str:
    """Complete ros2msg definition of a type: root text, then every nested type once."""
    return definition_from_root(type_name, _msg_share_file(type_name, '.msg').read_text())


def definition_from_root(type_name: str, root: str) -> str:
    """Complete ros2msg definition of a type whose root .msg text is given (a type without an
    installed interface package, e.g. tf2_msgs/TFMessage); nested types from the installed
    packages."""
    pkg, _ = split_type(type_name)
    parts = [root.rstrip('\n')]
    seen = set()
    todo = _field_types(pkg, root)
    while todo:
        dep = todo.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = _msg_share_file(dep, '.msg').read_text()
        parts += [SEPARATOR, f'MSG: {dep}', text.rstrip('\n')]
        todo += _field_types(dep.split('/')[0], text)
    return '\n'.join(parts) + '\n'


def type_hash(type_name: str) -> str:
    """RIHS01 type description hash of a type, from share/<pkg>/msg/<Type>.json."""
    path = _msg_share_file(type_name, '.json')
    want = full_type(type_name)
    for entry in json.loads(path.read_text()).get('type_hashes', []):
        if entry.get('type_name') == want:
            return str(entry['hash_string'])
    raise BagError(f'{path}: no type hash for {want}')


def has_leading_stamp(type_name: str) -> bool:
    """True if the CDR payload starts with a builtin_interfaces/Time (a Header or a Clock)."""
    for line in _msg_share_file(type_name, '.msg').read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            return line.split()[0] in ('Header', 'std_msgs/Header', 'builtin_interfaces/Time')
    return False


def leading_stamp_ns(data: bytes) -> Optional[int]:
    """The leading Time (sec int32, nanosec uint32) of a CDR payload in ns, or None."""
    if len(data) < 12 or data[0] != 0:
        return None
    fmt = '<iI' if data[1] & 1 else '>iI'
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


def message_class(type_name: str) -> Any:
    """The rosidl Python class of a type (needs the interface package's Python module)."""
    pkg, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f'type {type_name!r}: no Python message class ({exc})') from exc


# ---------------------------------------------------------------------------------------------
# Topics and QoS
# ---------------------------------------------------------------------------------------------

def qos_dict(reliability: str = 'reliable', durability: str = 'volatile',
             history: str = 'keep_last', depth: int = 10) -> Dict[str, Any]:
    """One offered QoS profile as rosbag2 v9 metadata spells it (policy names lower case)."""
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability, 'deadline': dict(DURATION_INFINITE),
        'lifespan': dict(DURATION_INFINITE), 'liveliness': 'automatic',
        'liveliness_lease_duration': dict(DURATION_INFINITE),
        'avoid_ros_namespace_conventions': False,
    }


@dataclass
class TopicInfo:
    """A recorded topic.

    Attributes:
        name: topic name, absolute ('/headneck/joint_states').
        type: 'pkg/msg/Type'.
        offered_qos: the publishers' offered QoS profiles (rosbag2 v9 dicts, see qos_dict).
        type_hash: RIHS01 hash; looked up from the installed type when empty.
        serialization_format: always 'cdr' here.
    """

    name: str
    type: str
    offered_qos: List[Dict[str, Any]] = field(default_factory=lambda: [qos_dict()])
    type_hash: str = ''
    serialization_format: str = 'cdr'


@dataclass
class TopicStats:
    """Per-topic counters of a bag (messages, payload bytes, first/last log time in ns)."""

    messages: int = 0
    bytes: int = 0
    first_ns: Optional[int] = None
    last_ns: Optional[int] = None


class BagWriter:
    """Write a rosbag2 MCAP bag directory.

    Args:
        directory: the bag directory; created; must not already hold a bag.
        chunk_bytes: a chunk is closed and written when its data exceed this size (bytes).
        compression: 'none' or 'lz4' (per chunk).
    """

    def __init__(self, directory: os.PathLike, chunk_bytes: int = 4 * 1024 * 1024,
                 compression: str = 'none') -> None:
        self.directory = Path(directory)
        if compression not in _COMPRESSION:
            raise BagError(f'compression {compression!r}: expected one of {sorted(_COMPRESSION)}')
        if chunk_bytes <= 0:
            raise BagError(f'chunk_bytes {chunk_bytes}: must be > 0')
        if (self.directory / METADATA_FILE).exists() or (
                self.directory.is_dir() and any(self.directory.glob('*.mcap'))):
            raise BagError(f'{self.directory}: already holds a bag')
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / f'{self.directory.name}_0.mcap'
        self._file = open(self.path, 'wb')
        self._writer = Writer(self._file, chunk_size=int(chunk_bytes),
                              compression=_COMPRESSION[compression])
        self._writer.start(profile='ros2', library='headneck_bag.bag')
        self._schemas: Dict[str, int] = {}
        self.topics: Dict[int, TopicInfo] = {}
        self.stats: Dict[int, TopicStats] = {}
        self.closed = False

    def add_topic(self, topic: TopicInfo) -> int:
        """Register a topic; return its channel id (use it in :meth:`write`)."""
        tname = full_type(topic.type)
        if tname not in self._schemas:
            self._schemas[tname] = self._writer.register_schema(
                name=tname, encoding='ros2msg', data=message_definition(tname).encode())
        thash = topic.type_hash or type_hash(tname)
        topic = TopicInfo(topic.name, tname, list(topic.offered_qos), thash,
                          topic.serialization_format)
        cid = self._writer.register_channel(
            topic=topic.name, message_encoding=topic.serialization_format,
            schema_id=self._schemas[tname],
            metadata={'offered_qos_profiles': _qos_yaml(topic.offered_qos),
                      'topic_type_hash': thash})
        self.topics[cid] = topic
        self.stats[cid] = TopicStats()
        return cid

    def write(self, channel: int, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Add one serialized (CDR) message; publish time defaults to the log time."""
        st = self.stats[channel]
        self._writer.add_message(channel_id=channel, log_time=int(log_time_ns), data=data,
                                 publish_time=int(log_time_ns if publish_time_ns is None
                                                  else publish_time_ns),
                                 sequence=st.messages)
        st.messages += 1
        st.bytes += len(data)
        if st.first_ns is None:
            st.first_ns = int(log_time_ns)
        st.last_ns = int(log_time_ns)

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (survives a process kill)."""
        self._writer.flush()
        self._file.flush()

    def close(self) -> Dict[str, Any]:
        """Write the summary, the rosbag2 metadata record and metadata.yaml; return metadata."""
        if self.closed:
            return read_metadata(self.directory)
        info = bag_metadata(self.path.name, list(self.topics.values()),
                            list(self.stats.values()))
        self._writer.add_metadata('rosbag2', {
            'serialized_metadata': yaml.safe_dump(info['rosbag2_bagfile_information'],
                                                  sort_keys=False),
            'ros_distro': ROS_DISTRO})
        self._writer.finish()
        self._file.close()
        write_metadata(self.directory, info)
        self.closed = True
        return info


def _qos_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False)


def bag_metadata(file_name: str, topics: Sequence[TopicInfo],
                 stats: Sequence[TopicStats]) -> Dict[str, Any]:
    """The metadata.yaml content (rosbag2 v9) of a one-file bag."""
    firsts = [s.first_ns for s in stats if s.first_ns is not None]
    lasts = [s.last_ns for s in stats if s.last_ns is not None]
    start = min(firsts) if firsts else 0
    duration = (max(lasts) - start) if lasts else 0
    count = sum(s.messages for s in stats)
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name, 'type': t.type, 'serialization_format': t.serialization_format,
                'offered_qos_profiles': [dict(p) for p in t.offered_qos],
                'type_description_hash': t.type_hash},
             'message_count': s.messages}
            for t, s in zip(topics, stats)],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': count}],
        'custom_data': None,
        'ros_distro': ROS_DISTRO,
    }}


def write_metadata(directory: os.PathLike, info: Mapping[str, Any]) -> None:
    """Write metadata.yaml atomically (tmp file + rename)."""
    path = Path(directory) / METADATA_FILE
    tmp = path.with_suffix('.yaml.tmp')
    tmp.write_text(yaml.safe_dump(dict(info), sort_keys=False))
    tmp.replace(path)


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------

def topics_of(directory: os.PathLike) -> List[TopicInfo]:
    """Topics of a bag (from metadata.yaml, else from the MCAP channels)."""
    directory = Path(directory)
    if (directory / METADATA_FILE).is_file():
        info = read_metadata(directory)
        out = []
        for entry in info.get('topics_with_message_count', []):
            tm = entry['topic_metadata']
            out.append(TopicInfo(tm['name'], tm['type'], list(tm.get('offered_qos_profiles')
                                                              or []),
                                 tm.get('type_description_hash', ''),
                                 tm.get('serialization_format', 'cdr')))
        return out
    out = []
    for path in mcap_files(directory):
        schemas, channels, _, _, _ = scan_mcap(path)
        for ch in channels.values():
            out.append(_topic_from_channel(ch, schemas))
    return out


def _topic_from_channel(ch: Channel, schemas: Mapping[int, Schema]) -> TopicInfo:
    qos_text = ch.metadata.get('offered_qos_profiles', '')
    try:
        qos = yaml.safe_load(qos_text) if qos_text else []
    except yaml.YAMLError:
        qos = []
    sch = schemas.get(ch.schema_id)
    return TopicInfo(ch.topic, sch.name if sch else '', list(qos or []),
                     ch.metadata.get('topic_type_hash', ''), ch.message_encoding)


def repair_bag(directory: os.PathLike, keep_original: bool = True) -> Dict[str, Any]:
    """Rebuild a killed bag: a complete MCAP from its complete chunks, and metadata.yaml.

    The truncated file is kept as ``<file>.truncated`` when keep_original. Returns the new
    metadata. A bag that already ended cleanly only gets its metadata.yaml (re)written.
    """
    directory = Path(directory)
    files = sorted(directory.glob('*.mcap'))
    if not files:
        raise BagError(f'{directory}: no .mcap file to repair')
    if len(files) > 1:
        raise BagError(f'{directory}: {len(files)} .mcap files; only one-file bags are handled')
    path = files[0]
    schemas, channels, messages, _, complete = scan_mcap(path)
    if not channels:
        raise BagError(f'{path}: no complete channel record; nothing to recover')
    topics = {cid: _topic_from_channel(ch, schemas) for cid, ch in channels.items()}
    stats = {cid: TopicStats() for cid in channels}
    for m in messages:
        st = stats[m.channel_id]
        st.messages += 1
        st.bytes += len(m.data)
        st.first_ns = m.log_time if st.first_ns is None else min(st.first_ns, m.log_time)
        st.last_ns = m.log_time if st.last_ns is None else max(st.last_ns, m.log_time)
    if not complete:
        tmp = path.with_suffix('.mcap.tmp')
        with open(tmp, 'wb') as f:
            w = Writer(f, compression=CompressionType.NONE)
            w.start(profile='ros2', library='headneck_bag.bag repair')
            sid = {}
            for s in schemas.values():
                sid[s.id] = w.register_schema(s.name, s.encoding, s.data)
            cmap = {}
            for cid, ch in channels.items():
                cmap[cid] = w.register_channel(ch.topic, ch.message_encoding,
                                               sid.get(ch.schema_id, 0), dict(ch.metadata))
            for m in messages:
                w.add_message(cmap[m.channel_id], m.log_time, m.data, m.publish_time,
                              m.sequence)
            info = bag_metadata(path.name, list(topics.values()), list(stats.values()))
            w.add_metadata('rosbag2', {
                'serialized_metadata': yaml.safe_dump(info['rosbag2_bagfile_information'],
                                                      sort_keys=False),
                'ros_distro': ROS_DISTRO})
            w.finish()
        if keep_original:
            path.replace(path.with_suffix('.mcap.truncated'))
        tmp.replace(path)
    info = bag_metadata(path.name, list(topics.values()), list(stats.values()))
    write_metadata(directory, info)
    return info


def bag_summary(directory: os.PathLike) -> Dict[str, Any]:
    """Counts of a bag for `bag info`: per topic (type, messages), total, start, duration."""
    info = read_metadata(directory)
    try:
        return _summary(directory, info)
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(f'{Path(directory) / METADATA_FILE}: field {exc} missing or '
                       'malformed') from None


def _summary(directory: os.PathLike, info: Mapping[str, Any]) -> Dict[str, Any]:
    return {
        'path': str(directory),
        'files': info.get('relative_file_paths', []),
        'storage': info.get('storage_identifier'),
        'version': info.get('version'),
        'messages': int(info.get('message_count', 0)),
        'start_ns': int(info['starting_time']['nanoseconds_since_epoch']),
        'duration_ns': int(info['duration']['nanoseconds']),
        'topics': [(e['topic_metadata']['name'], e['topic_metadata']['type'],
                    int(e['message_count']))
                   for e in info.get('topics_with_message_count', [])],
    }
