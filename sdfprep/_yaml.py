"""Bounded YAML loading of untrusted files: the limits are checked on the parser's events.

PyYAML builds a document's aliases by sharing, so a few hundred bytes of nested aliases
("billion laughs") become a value that any traversal (``repr`` in a message, ``str``,
``np.asarray``, equality) walks for billions of nodes. The composer and the constructors also
recurse once per nesting level, and some scalar conversions are superlinear (a sexagesimal
integer of n parts costs n big-integer multiplications). :func:`load_bounded_yaml` therefore
reads at most ``max_bytes``, parses the text to events (which builds nothing and allocates
at most the text) and refuses, before any object is constructed, a stream with more aliases,
more nodes once its aliases are followed, deeper nesting or longer scalars than its
:class:`YamlLimits`. Only then does it construct the value, with the caller's loader.

Used by the DexYCB reader (``meta.yml``, calibration files) and ``train --config``.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

import yaml

from .errors import DatasetError, SdfprepError


@dataclass(frozen=True)
class YamlLimits:
    """What a YAML file of one kind may hold.

    Attributes
    ----------
    max_bytes : int
        Size of the file, bytes (read at most one more).
    max_aliases : int
        Alias events (``*name``).
    max_nodes : int
        Scalars and collections once every alias is followed (an alias of an anchored
        collection counts all of that collection's nodes).
    max_depth : int
        Nesting of collections.
    max_scalar_chars : int
        Characters of one scalar.
    """

    max_bytes: int
    max_aliases: int
    max_nodes: int
    max_depth: int
    max_scalar_chars: int


def check_yaml_events(events, path, what: str, limits: YamlLimits, *,
                      kind: str = "YAML file", error: type[SdfprepError] = DatasetError) -> None:
    """Refuse a YAML event stream beyond ``limits`` before anything is built from it.

    Parameters
    ----------
    events : iterable of yaml.Event
        ``yaml.parse(text, Loader=...)``; consumed lazily, so the refusal comes at the first
        event past a limit.
    path : path
        The file, named in messages.
    what : str
        What the file is ("sequence meta.yml", "train config").
    limits : YamlLimits
    kind : str
        What a file within the limits is ("DexYCB YAML file"), for the messages' "not a ...".
    error : SdfprepError subclass
        Raised on a refusal.
    """
    sizes: dict[str, int] = {}  # anchor -> nodes of the anchored value, aliases followed
    open_: list[list] = []  # per open collection: [anchor, its nodes so far]
    total = aliases = 0

    def count(n: int):
        nonlocal total
        total += n
        if total > limits.max_nodes:
            raise error(f"{path}: {what} expands to more than {limits.max_nodes} YAML "
                        "nodes with its aliases followed; refusing a possible alias bomb")

    for ev in events:
        if isinstance(ev, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            count(1)
            open_.append([ev.anchor, 1])
            if len(open_) > limits.max_depth:
                raise error(f"{path}: {what} nests collections more than "
                            f"{limits.max_depth} deep; not a {kind}")
            continue
        if isinstance(ev, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            anchor, n = open_.pop()
        elif isinstance(ev, yaml.ScalarEvent):
            if len(ev.value) > limits.max_scalar_chars:
                raise error(f"{path}: {what} holds a scalar of {len(ev.value)} characters "
                            f"(at most {limits.max_scalar_chars}); not a {kind}")
            anchor, n = ev.anchor, 1
            count(1)
        elif isinstance(ev, yaml.AliasEvent):
            aliases += 1
            if aliases > limits.max_aliases:
                raise error(f"{path}: {what} holds more than {limits.max_aliases} YAML "
                            "aliases; refusing a possible alias bomb")
            # an alias of a collection still open (a recursive alias) counts 1
            anchor, n = None, sizes.get(ev.anchor, 1)
            count(n)
        else:
            continue
        if anchor is not None:
            sizes[anchor] = n
        if open_:
            open_[-1][1] += n


def load_bounded_yaml(path: str | os.PathLike, what: str, limits: YamlLimits, *,
                      loader: type, kind: str = "YAML file",
                      error: type[SdfprepError] = DatasetError):
    """Read and construct a YAML file within ``limits`` (see the module docstring).

    Parameters
    ----------
    path : path
    what : str
        What the file is, for messages.
    limits : YamlLimits
    loader : yaml.SafeLoader subclass
        Parses (its resolvers decide the events' implicit tags) and constructs.
    kind : str
        What a file within the limits is, for the messages' "not a ...".
    error : SdfprepError subclass
        Raised, naming the file, when it is missing, not a regular file, unreadable, not
        UTF-8, not YAML, beyond
        the limits, or holds a value the loader cannot convert.

    Returns
    -------
    object
        The document's value (None for an empty file).
    """
    path = Path(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # a FIFO or a device never ends
            raise error(f"{path}: {what} is not a regular file")
        with open(path, "rb") as fh:
            data = fh.read(limits.max_bytes + 1)
        if len(data) > limits.max_bytes:
            raise error(f"{path}: {what} is larger than {limits.max_bytes} bytes; not a {kind}")
        text = data.decode("utf-8")
        check_yaml_events(yaml.parse(text, Loader=loader), path, what, limits, kind=kind,
                          error=error)
        return yaml.load(text, Loader=loader)  # noqa: S506 - callers pass SafeLoader subclasses
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read {what} ({exc})") from exc
    except yaml.YAMLError as exc:
        raise error(
            f"{path}: {what} is not valid YAML ({str(exc).splitlines()[0][:200]})") from exc
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, OverflowError) as exc:
        # PyYAML's constructors raise these for values they cannot convert (found by
        # tests/hostile/test_fuzz.py): ``2020-13-45`` (ValueError), ``!!int ''`` (IndexError),
        # ``!!bool maybe`` (KeyError), ``!!timestamp x`` (AttributeError)
        raise error(f"{path}: {what} holds a value YAML cannot convert "
                    f"({type(exc).__name__}: {str(exc)[:200]})") from exc


__all__ = ["YamlLimits", "check_yaml_events", "load_bounded_yaml"]
