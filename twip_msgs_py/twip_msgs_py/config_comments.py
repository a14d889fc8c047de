"""The comment beside each key of the config files, as the description of its ROS parameter.

Why: every leaf of config/*.yaml is declared as a parameter of its node, and its meaning, unit
and source (equation, table, issue) are already written once, as the comment on its line. Reading
them here makes ``ros2 param describe /cascade velocity.psi_ref_limit_deg`` say what the file
says, instead of a second copy that could drift. PyYAML drops comments, so this reads lines:

    key: value   # comment            -> the comment of <section>.<...>.key
                 # more comment       -> continues it (a comment-only line, indented past the key)

Pure Python, no ROS import.
"""
from __future__ import annotations

import functools
import pathlib
import re

_KEY = re.compile(r"^(?P<indent> *)(?P<key>[^\s#:][^:#]*?|\"[^\"]*\"):(?P<rest>.*)$")


def _split_comment(rest: str):
    """(value text, comment or None) of what follows ``key:`` (a '#' inside quotes is text)."""
    quote = None
    for i, ch in enumerate(rest):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "#" and (i == 0 or rest[i - 1].isspace()):
            return rest[:i].strip(), rest[i + 1:].strip()
    return rest.strip(), None


def file_comments(path) -> dict:
    """{(section, dotted key below ros__parameters): comment} of one ROS 2 parameter file."""
    out: dict = {}
    stack: list = []  # (indent, key) of the enclosing keys
    last = None  # the key whose comment a comment-only line continues, with its indent
    for line in pathlib.Path(path).read_text(encoding="utf-8").splitlines():
        text = line.strip()
        if not text:
            last = None
            continue
        indent = len(line) - len(line.lstrip(" "))
        if text.startswith("#"):
            if last is not None and indent > last[1]:
                out[last[0]] = f"{out[last[0]]} {text[1:].strip()}".strip()
            else:
                last = None
            continue
        m = _KEY.match(line)
        if not m:
            last = None
            continue
        key = m["key"].strip('"')
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, key))
        path_keys = [k for _, k in stack]
        value, comment = _split_comment(m["rest"])
        if len(path_keys) < 3 or path_keys[1] != "ros__parameters" or comment is None:
            last = None
            continue
        where = (path_keys[0], ".".join(path_keys[2:]))
        out[where] = comment
        last = (where, indent)
    return out


@functools.lru_cache(maxsize=None)
def _index(config_dir: str) -> dict:
    out: dict = {}
    for path in sorted(pathlib.Path(config_dir).glob("*.yaml")):
        for (section, key), comment in file_comments(path).items():
            out[(section, key)] = (comment, path.name)
    return out


def describe(node_name: str, name: str, config_dir=None) -> str | None:
    """The comment of parameter ``name`` of node ``node_name``, with its file: from the node's
    own section, else ``/**``; None if neither has it (another node's comment on a key of the
    same name may mean something else)."""
    if config_dir is None:
        from twip_msgs_py.paths import config_dir as find
        config_dir = find()
    idx = _index(str(config_dir))
    hit = idx.get((node_name, name)) or idx.get(("/**", name))
    return None if hit is None else f"{hit[0]} ({hit[1]})"
