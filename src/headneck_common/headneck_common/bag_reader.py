"""THE reader of rosbag2 MCAP bags (ROS-free: the ``mcap`` and ``mcap_ros2`` libraries).

One reader for every tool that reads a recorded bag: the report and the sickness tool
(headneck_analysis), the trial summary and ``bag info`` (headneck_bag), the player's bag source
(perturbation_player). It lives in headneck_common because those packages must not depend on
each other; writing and repair stay in :mod:`headneck_bag.bag`.

A bag is a directory holding ``metadata.yaml`` (rosbag2 version 9) and its ``.mcap`` files, or
one ``.mcap`` file. Closed bags are read through their index in log-time order; a bag whose
recorder was killed has no summary and is read sequentially up to its last complete record by
:func:`read_messages`, while :func:`read_decoded` (complete trials) refuses it with a
:class:`BagError` that says to run ``bag repair``.
"""

from dataclasses import dataclass
import os
from pathlib import Path
import struct
from typing import Any, Collection, Dict, Iterator, List, Optional, Sequence, Tuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import yaml

from headneck_common.user_input import UserInputError

METADATA_FILE = 'metadata.yaml'
"""The rosbag2 metadata file of a bag directory."""


class BagError(UserInputError, RuntimeError):
    """A bag cannot be written, read or repaired; the text names the file and the problem.

    A UserInputError (exit 2 in every tool) and a RuntimeError (callers that catch either
    see it)."""


def read_metadata(directory: os.PathLike) -> Dict[str, Any]:
    """Parse metadata.yaml; BagError naming the file if missing or malformed."""
    path = Path(directory) / METADATA_FILE
    if not path.is_file():
        raise BagError(f'{path}: missing (after a crash, run `bag repair {directory}`)')
    try:
        info = yaml.safe_load(path.read_text())
        info = info['rosbag2_bagfile_information']
        int(info['version'])
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise BagError(f'{path}: not a rosbag2 metadata file ({exc})') from exc
    return info


@dataclass
class BagMessage:
    """One message of a bag: topic, type, CDR bytes, log and publish time (ns)."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


MCAP_MAGIC = b'\x89MCAP0\r\n'
"""The 8 bytes every MCAP file starts (and a complete one ends) with (MCAP specification)."""


def mcap_files(path: os.PathLike) -> List[Path]:
    """The MCAP files of a bag given as its directory (from metadata.yaml if present, else the
    directory's *.mcap) or as one .mcap file; BagError naming the path otherwise."""
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        return [path]
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    if not path.is_dir():
        raise BagError(f'{path}: not a bag (expected a bag directory or a .mcap file)')
    meta = path / METADATA_FILE
    if meta.is_file():
        files = [path / p for p in read_metadata(path).get('relative_file_paths', [])]
    else:
        files = sorted(path.glob('*.mcap'))
    if not files:
        raise BagError(f'{path}: not a bag (no .mcap file)')
    for f in files:
        if not f.is_file():
            raise BagError(f'{f}: listed in {meta} but missing')
    return files


Scan = Tuple[Dict[int, Schema], Dict[int, Channel], List[Message], List[Metadata], bool]


def scan_mcap(path: Path) -> Scan:
    """Stream every complete record of a (possibly truncated) MCAP file.

    Returns schemas, channels, messages, metadata and whether the file ended cleanly.
    """
    schemas: Dict[int, Schema] = {}
    channels: Dict[int, Channel] = {}
    messages: List[Message] = []
    metadata: List[Metadata] = []
    complete = False
    with open(path, 'rb') as f:
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metadata.append(rec)
            complete = True
        except (McapError, EOFError, struct.error, ValueError):
            # the tail after the last complete record is cut off (process killed mid-write)
            complete = False
    return schemas, channels, messages, metadata, complete


_Record = Tuple[Optional[Schema], Channel, Message]


def _records(path: os.PathLike, topics: Optional[Sequence[str]],
             complete: bool) -> Iterator[_Record]:
    """(schema, channel, message) of every message on ``topics`` (None: all) of a bag, in
    log-time order (file order for an unindexed, killed bag). ``complete``: a file without
    its summary (the recorder was killed) is a BagError that says to run ``bag repair``
    instead of being read up to its last complete chunk."""
    want = set(topics) if topics else None
    for file in mcap_files(path):
        with open(file, 'rb') as f:
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f'{file}: not an MCAP file (no MCAP magic at the start)')
            f.seek(0)
            reader = make_reader(f)
            try:
                summary = reader.get_summary()
            except (McapError, EOFError, struct.error, ValueError):
                summary = None
            if summary is not None and summary.chunk_indexes:
                yield from reader.iter_messages(topics=list(want) if want else None,
                                                log_time_order=True)
                continue
        schemas, channels, messages, _, ended = scan_mcap(file)
        if complete and not ended:
            bag_dir = file.parent if Path(path).is_file() else Path(path)
            raise BagError(f'{file}: truncated MCAP (the recording was cut off); run '
                           f'`bag repair {bag_dir}` first')
        for msg in messages:
            ch = channels[msg.channel_id]
            if want is None or ch.topic in want:
                yield schemas.get(ch.schema_id), ch, msg


def read_messages(directory: os.PathLike,
                  topics: Optional[Sequence[str]] = None) -> Iterator[BagMessage]:
    """Messages of a bag in log-time order (file order for an unindexed, killed bag).

    Works on closed bags (indexed reading) and on killed ones (sequential reading up to the
    last complete chunk).
    """
    for schema, channel, msg in _records(directory, topics, complete=False):
        yield BagMessage(channel.topic, schema.name if schema else '', msg.data, msg.log_time,
                         msg.publish_time)


def read_decoded(path: os.PathLike, topics: Optional[Sequence[str]] = None,
                 decode: Optional[Collection[str]] = None) -> Iterator[Tuple[str, int, Any]]:
    """(topic, log time ns, decoded message) of a complete bag (directory or .mcap file) in
    log-time order: THE reader of recorded bags (report, trial summary, sickness,
    the player's bag source).

    ``topics``: the topics read (None: all); ``decode``: the topics whose messages are decoded
    (None: all read), the others are yielded with message None (to count them cheaply).

    ROS-free: messages are decoded from the bag's own ros2msg schemas (``mcap_ros2``'s
    decoder; fields as in the .msg files, e.g. ``msg.header.stamp.sec``). A killed,
    unrepaired bag is a BagError that says to run ``bag repair``; a file that is not MCAP or
    a record that cannot be decoded is a BagError naming the file.
    """
    factory = DecoderFactory()
    decoders: Dict[str, Any] = {}
    try:
        for schema, channel, msg in _records(path, topics, complete=True):
            if decode is not None and channel.topic not in decode:
                yield channel.topic, msg.log_time, None
                continue
            dec = decoders.get(channel.topic)
            if dec is None:
                dec = factory.decoder_for(channel.message_encoding, schema)
                if dec is None:
                    raise BagError(f'{path}: topic {channel.topic}: no decoder for encoding '
                                   f'{channel.message_encoding!r}')
                decoders[channel.topic] = dec
            yield channel.topic, msg.log_time, dec(msg.data)
    except BagError:
        raise
    except Exception as exc:  # the mcap readers/decoder raise many types; re-raised, named
        raise BagError(f'{path}: not a readable MCAP bag ({exc})') from exc


def topic_types(path: os.PathLike) -> Dict[str, str]:
    """{topic: type name ('pkg/msg/Type')} of the channels of a bag (directory or .mcap
    file), from the MCAP summary, or by a sequential scan of a file without one."""
    types: Dict[str, str] = {}
    for file in mcap_files(path):
        with open(file, 'rb') as f:
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f'{file}: not an MCAP file (no MCAP magic at the start)')
            f.seek(0)
            try:
                summary = make_reader(f).get_summary()
            except (McapError, EOFError, struct.error, ValueError):
                summary = None
        if summary is not None:
            schemas, channels = summary.schemas, summary.channels
        else:
            schemas, channels, _, _, _ = scan_mcap(file)
        for ch in channels.values():
            schema = schemas.get(ch.schema_id)
            types[ch.topic] = schema.name if schema is not None else ''
    return types
