"""The one check every config section goes through: unknown and missing keys, named.

Why shared: the control cores, the design toolkit, the simulator and the drivers all read
sections of config/*.yaml; a typo must never fall back to a default, and the error must name the
full key the same way everywhere. Pure Python (no ROS import). Each caller passes its own error
class (ParamError, SimConfigError, ...), so its callers keep catching what they caught.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping, Type


class ConfigFileError(ValueError):
    """A config file that is not valid YAML; names the file, line and column."""


def load_yaml(path) -> Any:
    """The YAML document of ``path``; a syntax error becomes ConfigFileError naming the file
    and where in it (instead of a parser traceback)."""
    import yaml
    with open(path, encoding="utf-8") as fh:
        try:
            # libyaml's loader where PyYAML has it (the same documents, ~10x faster: every node
            # reads several config files at start-up)
            return yaml.load(fh, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f": line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            what = getattr(e, "problem", None) or str(e).splitlines()[0]
            raise ConfigFileError(f"{path}{where}: not valid YAML: {what}") from None


def check_keys(params: Mapping[str, Any], required: Iterable[str], optional: Iterable[str] = (),
               where: str = "", error: Type[Exception] = ValueError) -> None:
    """Raise ``error`` naming ``where.key`` for a non-mapping, an unknown or a missing key."""
    if not isinstance(params, Mapping):
        raise error(f"{where}: parameters must be a mapping, got {params!r}")
    required = tuple(required)
    known = set(required) | set(optional)
    dot = f"{where}." if where else ""
    unknown = sorted(set(params) - known)
    if unknown:
        raise error(f"{where}: unknown key(s) {[dot + k for k in unknown]}; known: "
                    f"{sorted(known)}")
    missing = sorted(set(required) - set(params))
    if missing:
        raise error(f"{where}: missing key(s) {[dot + k for k in missing]}")
