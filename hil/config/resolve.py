"""Resolution: the schema's defaults, layers merged onto them, and every key checked.

``defaults`` gives the raw tree of every default; ``merge`` lays one raw layer (a preset, the
scenario file, an override) over another, refusing a key the schema does not know;
``validate`` checks each key with its field and returns the normalised tree. None of these
looks at two keys together (``hil.config.schema.check_cross_fields`` does) or at the model
(``hil.build.check``).
"""

from __future__ import annotations

import copy

from hil.config.fields import ListOf, Tagged
from hil.errors import ConfigError

__all__ = ["defaults", "merge", "validate"]


def defaults(node: dict) -> dict:
    """The raw tree of every default of ``node`` (a tagged node: its default kind's; a list:
    empty)."""
    out = {}
    for k, v in node.items():
        if isinstance(v, dict):
            out[k] = defaults(v)
        elif isinstance(v, Tagged):
            out[k] = {"kind": v.default_kind, **defaults(v.kinds[v.default_kind])}
        elif isinstance(v, ListOf):
            out[k] = []
        else:
            out[k] = copy.deepcopy(v.default)
    return out


def merge(base: dict, top: dict, schema: dict, where: str, prefix: str = "") -> dict:
    """Merge ``top`` into ``base`` (both raw), refusing keys the schema does not know.

    Parameters
    ----------
    base, top : dict
        Raw trees; ``base`` is updated and returned.
    schema : dict
        The (sub-)schema both follow.
    where : str
        The layer ``top`` comes from, for the messages (a file, ``--set KEY``).
    prefix : str
        Dotted key of ``schema``, with its trailing dot.
    """
    if not isinstance(top, dict):
        raise ConfigError(prefix.rstrip(".") or where, f"expected a mapping, got {top!r}")
    for k, v in top.items():
        key = f"{prefix}{k}"
        if not isinstance(k, str) or k not in schema:
            known = ", ".join(sorted(schema))
            raise ConfigError(key, f"unknown key (in {where}); known keys here: {known}")
        node = schema[k]
        if isinstance(node, dict):
            base[k] = merge(dict(base.get(k) or {}), v, node, where, key + ".")
        elif isinstance(node, Tagged):
            if not isinstance(v, dict):
                raise ConfigError(key, f"expected a mapping with 'kind', got {v!r}")
            kind = v.get("kind", base.get(k, {}).get("kind", node.default_kind))
            if kind not in node.kinds:
                raise ConfigError(f"{key}.kind", f"expected one of {', '.join(node.kinds)}; "
                                  f"got {kind!r}")
            prev = base.get(k) or {}
            # Keys of the same kind carry over (a --set changes one field); another kind
            # starts from its own defaults.
            old = {kk: vv for kk, vv in prev.items() if kk != "kind"} \
                if prev.get("kind") == kind else {}
            sub = {kk: vv for kk, vv in v.items() if kk != "kind"}
            base[k] = {"kind": kind, **merge(old, sub, node.kinds[kind], where, key + ".")}
        elif isinstance(node, ListOf):
            if not isinstance(v, list):
                raise ConfigError(key, f"expected a list, got {v!r}")
            base[k] = copy.deepcopy(v)
        else:
            base[k] = v
    return base


def validate(raw: dict, schema: dict, prefix: str = "") -> dict:
    """Check every key of ``raw`` with its field; the normalised tree of every key.

    Parameters
    ----------
    raw : dict
        The merged raw tree.
    schema : dict
        The (sub-)schema it follows.
    prefix : str
        Dotted key of ``schema``, with its trailing dot.

    Raises
    ------
    ConfigError
        The first key (in schema order) that is unknown or fails its field's check.
    """
    for k in raw:  # what merge has not seen: list-index overrides (``a.0=...``) land here
        if k not in schema:
            raise ConfigError(f"{prefix}{k}", "unknown key; known keys here: "
                              f"{', '.join(sorted(schema))}")
    out = {}
    for k, node in schema.items():
        key = f"{prefix}{k}"
        v = raw.get(k)
        if isinstance(node, dict):
            out[k] = validate(v or {}, node, key + ".")
        elif isinstance(node, Tagged):
            kind = (v or {}).get("kind", node.default_kind)
            sub = {kk: vv for kk, vv in (v or {}).items() if kk != "kind"}
            out[k] = {"kind": kind, **validate(_fill(sub, node.kinds[kind]), node.kinds[kind],
                                               key + ".")}
        elif isinstance(node, ListOf):
            items = []
            for i, item in enumerate(v or []):
                ikey = f"{key}.{i}"
                if not isinstance(item, dict) or item.get("kind") not in node.kinds:
                    raise ConfigError(f"{ikey}.kind", "expected a mapping with kind one of "
                                      f"{', '.join(node.kinds)}; got {item!r}")
                sub_schema = node.kinds[item["kind"]]
                for kk in item:
                    if kk != "kind" and kk not in sub_schema:
                        raise ConfigError(f"{ikey}.{kk}", "unknown key; known keys here: "
                                          f"kind, {', '.join(sub_schema)}")
                sub = {kk: vv for kk, vv in item.items() if kk != "kind"}
                items.append({"kind": item["kind"],
                              **validate(_fill(sub, sub_schema), sub_schema, ikey + ".")})
            out[k] = items
        else:
            try:
                out[k] = node.check(node.default if v is None and k not in raw else v)
            except ValueError as exc:
                raise ConfigError(key, str(exc)) from None
    return out


def _fill(sub: dict, schema: dict) -> dict:
    filled = defaults(schema)
    for kk, vv in sub.items():
        if kk not in schema:
            raise ConfigError(kk, f"unknown key; known keys here: {', '.join(schema)}")
        filled[kk] = vv
    return filled
