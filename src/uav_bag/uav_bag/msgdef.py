"""Message definitions as rosbag2's MCAP storage plugin writes them (schema encoding ``ros2msg``).

The schema data of a type is its ``.msg`` text followed by the text of every nested type it
references (recursively, each once), each preceded by a line of 80 ``=`` and ``MSG: pkg/Type``,
exactly as ``rosbag2_storage_mcap``'s ``MessageDefinitionCache::get_full_text`` concatenates them.
The ``.msg`` files live under ``<prefix>/share/<pkg>/msg/``; prefixes come from the ament index.
Pure Python (ament_index_python only); never imports rclpy.
"""
import json
import os
import re
from typing import Dict, Optional, Set, Tuple

from uav_bag.errors import DefinitionNotFoundError

#: ``pkg/Type`` or ``pkg/msg/Type`` (the forms rosbag2 accepts)
_TYPENAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
#: field types of a .msg text; the same expression as rosbag2's MSG_FIELD_TYPE_REGEX
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
_DELIMITER = '=' * 80 + '\n'
_MAX_DEPTH = 50


def split_type_name(type_name: str) -> Tuple[str, str, str]:
    """Split ``pkg/msg/Type`` (or ``pkg/Type``) into ``(pkg, 'msg', Type)``.

    Raises :class:`DefinitionNotFoundError` naming the type if it has another form.
    """
    match = _TYPENAME.match(type_name)
    if match is None:
        raise DefinitionNotFoundError(
            f'message type name {type_name!r} is not of the form pkg/msg/Type')
    return match.group(1), (match.group(2) or 'msg/').rstrip('/'), match.group(3)


def _share_dir(package: str) -> str:
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
    try:
        return get_package_share_directory(package)
    except PackageNotFoundError:
        raise DefinitionNotFoundError(
            f'package {package!r} is not in the ament index (AMENT_PREFIX_PATH); '
            'is the workspace sourced?') from None


class MessageDefinitions:
    """Cache of ``.msg`` texts, full concatenated definitions and type hashes, by type name."""

    def __init__(self):
        self._texts: Dict[str, str] = {}
        self._full: Dict[str, str] = {}
        self._hashes: Dict[str, str] = {}

    def msg_text(self, type_name: str) -> str:
        """Return the raw text of one ``.msg`` file (``pkg/msg/Type`` or ``pkg/Type``)."""
        pkg, ns, name = split_type_name(type_name)
        key = f'{pkg}/{ns}/{name}'
        text = self._texts.get(key)
        if text is None:
            path = os.path.join(_share_dir(pkg), ns, name + '.msg')
            try:
                with open(path, encoding='utf-8') as f:
                    text = f.read()
            except OSError as exc:
                raise DefinitionNotFoundError(
                    f'no definition of {type_name!r}: cannot read {path} ({exc.strerror})'
                ) from None
            self._texts[key] = text
        return text

    @staticmethod
    def dependencies(text: str, package: str) -> Set[str]:
        """Nested type names a .msg text references, as written (``pkg/Type``), no primitives."""
        deps = set()
        for match in _FIELD_TYPE.finditer(text):
            field_type = match.group(1)
            if field_type in _PRIMITIVES:
                continue
            deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
        return deps

    def full_text(self, type_name: str) -> str:
        """Return the complete ``ros2msg`` schema text of ``type_name`` (rosbag2's form)."""
        full = self._full.get(type_name)
        if full is not None:
            return full
        seen: Set[str] = set()

        def append(name: str, depth: int) -> str:
            if depth <= 0:
                raise DefinitionNotFoundError(
                    f'definition of {type_name!r} nests deeper than {_MAX_DEPTH} levels')
            text = self.msg_text(name)
            result = text
            for dep in sorted(self.dependencies(text, split_type_name(name)[0])):
                if dep not in seen:
                    seen.add(dep)
                    result += '\n' + _DELIMITER + 'MSG: ' + dep + '\n' + append(dep, depth - 1)
            return result

        full = append(type_name, _MAX_DEPTH)
        self._full[type_name] = full
        return full

    def type_hash(self, type_name: str) -> str:
        """Return the ``RIHS01_...`` hash from rosidl's ``<Type>.json`` ('' if not there)."""
        cached = self._hashes.get(type_name)
        if cached is not None:
            return cached
        value = ''
        try:
            pkg, ns, name = split_type_name(type_name)
            path = os.path.join(_share_dir(pkg), ns, name + '.json')
            with open(path, encoding='utf-8') as f:
                doc = json.load(f)
            full = f'{pkg}/{ns}/{name}'
            value = next((h['hash_string'] for h in doc.get('type_hashes', ())
                          if h.get('type_name') == full), '')
        except (DefinitionNotFoundError, OSError, ValueError, KeyError, TypeError):
            value = ''  # a hash is optional metadata; rosbag2 also writes '' when unknown
        self._hashes[type_name] = value
        return value


_DEFAULT: Optional[MessageDefinitions] = None


def default_definitions() -> MessageDefinitions:
    """Return the process-wide :class:`MessageDefinitions` cache."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = MessageDefinitions()
    return _DEFAULT
