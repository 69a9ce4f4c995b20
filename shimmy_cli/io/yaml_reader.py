"""YAML config text: PyYAML's SafeLoader made strict, imported only for a YAML config (TOML
configs, the usual ones, never pay for importing PyYAML)."""

from __future__ import annotations

import re
from typing import Any

import yaml

from shimmy_cli.io.messages import short as _short

#: Values a YAML document may expand to through its aliases ("billion laughs").
MAX_YAML_NODES = 100_000

__all__ = ["load_yaml"]


class _YamlLoader(yaml.SafeLoader):
    """SafeLoader that reads ``1e6`` and ``2.5e-3`` as floats, as TOML and YAML 1.2 do, reads
    no YAML 1.1 base-60 numbers (``3:09`` is a string, not 189), and refuses duplicate keys
    (TOML does; the last one silently winning would hide a mistake). YAML 1.1's merge key
    (``<<: *base``) works: the mapping's own keys override the merged ones, as the spec says."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # no constructor of its own: the base class flattens it into the mapping
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:
                continue  # an unhashable key: the base class reports it
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {_short(key)}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        # PyYAML's constructors raise bare ValueError & co. on values such as 2001-13-45,
        # 0x_ or `!!int ''`: report them as YAML errors at the node, with line and column.
        try:
            return super().construct_object(node, deep=deep)
        except yaml.YAMLError:
            raise
        except (ArithmeticError, AttributeError, LookupError, TypeError, ValueError) as exc:
            kind = str(node.tag).rsplit(":", 1)[-1]
            raise yaml.constructor.ConstructorError(
                None, None, f"invalid {kind} {_short(node.value)}: {exc}", node.start_mark
            ) from None


def load_yaml(text: str) -> Any:
    """One YAML document, its alias expansion bounded before anything is built from it."""
    loader = _YamlLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def _check_expansion(root: yaml.Node) -> None:
    """Refuse a document whose aliases expand to more than MAX_YAML_NODES values (counted
    with each node's size remembered, so the count itself stays cheap)."""
    size: dict[int, int] = {}
    order, todo = [], [root]
    while todo:  # post-order without recursion
        node = todo.pop()
        if id(node) in size:
            continue
        size[id(node)] = -1
        order.append(node)
        todo.extend(_children(node))
    for node in reversed(order):
        total = 1 + sum(size[id(c)] for c in _children(node))
        if total > MAX_YAML_NODES:
            mark = node.start_mark
            raise yaml.YAMLError(
                f"its aliases expand to more than {MAX_YAML_NODES:,} values (at line "
                f"{mark.line + 1}, column {mark.column + 1}); a config needs far fewer"
            )
        size[id(node)] = total


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [x for pair in node.value for x in pair]
    return []


# YAML 1.1's base-60 numbers (``3:09`` = 189) and leading-zero octals (``012`` = 10) go:
# such text stays a string, which validation then refuses as not a number
_YamlLoader.yaml_implicit_resolvers = {
    first: [
        (tag, regexp)
        for tag, regexp in resolvers
        if not (
            tag in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float") and ":" in regexp.pattern
        )
    ]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_INT_1_1 = re.compile(
    r"""^(?:[-+]?0b[0-1_]+|[-+]?(?:0|[1-9][0-9_]*)|[-+]?0x[0-9a-fA-F_]+)$""", re.X
)
_FLOAT_1_1 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+][0-9]+)?|\.[0-9][0-9_]*(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""",
    re.X,
)
_YamlLoader.add_implicit_resolver("tag:yaml.org,2002:int", _INT_1_1, list("-+0123456789"))
_YamlLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_1, list("-+0123456789."))
_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"^[-+]?(?:\d[\d_]*(?:\.\d*)?|\.\d+)[eE][-+]?\d+$|^[-+]?\d[\d_]*\.\d*$|^[-+]?\.\d+$"
    ),
    list("-+0123456789."),
)
