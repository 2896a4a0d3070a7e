"""YAML loading that refuses duplicate keys (PyYAML silently keeps the last one).

A config file with the same key twice (``hover_max_pwm: 60`` ... ``hover_max_pwm: 0``) runs with
a value its author did not mean; this loader raises instead, naming the key and its line.
Pure Python.
"""
import yaml


class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A mapping holds the same key twice."""


class StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that raises :class:`DuplicateKeyError` on a repeated key."""


def _construct_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise DuplicateKeyError(
                None, None, f'duplicate key {key!r} (first on line {seen[key] + 1})',
                key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def safe_load(stream):
    """``yaml.safe_load`` that refuses duplicate keys."""
    return yaml.load(stream, Loader=StrictLoader)  # noqa: S506 - StrictLoader is a SafeLoader
