"""Base types of the case-file schema and the one validation path: pydantic errors -> ``CaseError``.

Every table of a case file is a ``Strict`` pydantic model (unknown keys, nan and inf refused,
frozen). Tables that come in kinds (shapes, materials, interface laws, temperature fields) are
discriminated unions built with ``tagged``: the kind key (``type``, ``law``, ``kind``) selects
the spec, and every spec has a ``build()`` that returns the engine object.

``validate`` turns a pydantic ``ValidationError`` into one ``CaseError`` naming the file, the
key in case-file spelling (``tools[0].shape.radius_mm``) and the allowed range (the field's
description), identically on every MPI rank.
"""

from __future__ import annotations

import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from drape_fenicsx.errors import CaseError

UNITS = "mm-N-s-MPa-degC"
Vec3 = tuple[float, float, float]
Point2 = tuple[float, float]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # TOML has nan and inf


def allowed(description: str) -> dict:
    """Field keyword arguments stating the allowed range (shown in error messages)."""
    return {"description": description}


# kinds of every tagged union: frozenset(tags) -> (what the kind is called, its key)
UNION_LABELS: dict[frozenset, tuple[str, str]] = {}


def _tag(member, key: str) -> str:
    return typing.get_args(member.model_fields[key].annotation)[0]


def tagged(label: str, members, key: str = "type"):
    """A discriminated union of spec models on ``key`` (e.g. the shape ``type``)."""
    members = tuple(members)
    UNION_LABELS[frozenset(_tag(m, key) for m in members)] = (label, key)
    return Annotated[Union[members], Field(discriminator=key)]


def tags_of(union) -> list[str]:
    """The kind names of a ``tagged`` union, in declaration order."""
    inner = typing.get_args(union)[0]
    key = typing.get_args(union)[1].discriminator
    return [_tag(m, key) for m in typing.get_args(inner)]


def check_table(x, y, names=("x", "y")):
    """A table's abscissae strictly increase and match its values in number."""
    if len(x) != len(y):
        raise ValueError(f"{names[0]} and {names[1]} must have the same length")
    if any(b <= a for a, b in zip(x, x[1:])):
        raise ValueError(f"{names[0]} must be strictly increasing")


class TableSpec(Strict):
    x: list[float] = Field(min_length=2, **allowed("at least 2 strictly increasing values"))
    y: list[float] = Field(min_length=2, **allowed("as many values as x"))

    @model_validator(mode="after")
    def _check(self):
        check_table(self.x, self.y)
        return self

    def build(self):
        from drape_fenicsx.tables import Table1D

        return Table1D(tuple(self.x), tuple(self.y))


# ----------------------------------------------------------------------------- errors
def _unwrap(ann):
    """Strip Annotated and Optional."""
    while True:
        if typing.get_origin(ann) is Annotated:
            ann = typing.get_args(ann)[0]
            continue
        args = typing.get_args(ann)
        if typing.get_origin(ann) in (Union, getattr(__import__("types"), "UnionType", Union)) and type(None) in args:
            rest = tuple(a for a in args if a is not type(None))
            ann = rest[0] if len(rest) == 1 else Union[rest]
            continue
        return ann


def _options(ann) -> tuple:
    ann = _unwrap(ann)
    if typing.get_origin(ann) in (Union, getattr(__import__("types"), "UnionType", Union)):
        return tuple(_unwrap(a) for a in typing.get_args(ann))
    return (ann,)


def _type_name(t) -> str:
    return getattr(t, "__name__", None) if typing.get_origin(t) is None else str(t).replace("typing.", "")


def _walk(model, loc):
    """(key in case-file spelling, description of the field, model holding the last key,
    annotation at the location)."""
    ann, shown, desc, holder = model, [], None, model
    for part in loc:
        opts = _options(ann) if ann is not None else ()
        if isinstance(part, str) and part.startswith("function-"):  # a member with validators
            part = re.sub(r"^.*[\[, ](\w+)\]$", r"\1", part)
        if len(opts) > 1:  # a union: pydantic names the member (tag or type) in the location
            hit = None
            for o in opts:
                if isinstance(o, type) and issubclass(o, BaseModel):
                    tagged_as = [f for f in ("type", "law", "kind") if f in o.model_fields
                                 and typing.get_args(o.model_fields[f].annotation) == (part,)]
                    if tagged_as or o.__name__ == part:
                        hit = o
                        break
                elif _type_name(o) == part:
                    hit = o
                    break
            if hit is not None:
                ann = hit
                continue
        ann = opts[0] if len(opts) == 1 else None
        origin = typing.get_origin(ann)
        if isinstance(part, int) and origin in (list, tuple):
            shown.append(part)
            ann = typing.get_args(ann)[0]
        elif origin is dict:
            shown.append(part)
            ann = typing.get_args(ann)[1]
        elif isinstance(ann, type) and issubclass(ann, BaseModel) and part in ann.model_fields:
            holder = ann
            info = ann.model_fields[part]
            desc = info.description
            shown.append(part)
            ann = info.annotation
        else:
            shown.append(part)
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                holder = ann
            ann = None
    key = ""
    for p in shown:
        key += f"[{p}]" if isinstance(p, int) else (f".{p}" if key else str(p))
    return key, desc, holder, ann


def _union_kinds(ann):
    """(label, key, tags) of the tagged union at an annotation, or None."""
    models = [o for o in _options(ann) if isinstance(o, type) and issubclass(o, BaseModel)] if ann is not None else []
    for key in ("type", "law", "kind"):
        if models and all(key in m.model_fields for m in models):
            tags = [_tag(m, key) for m in models]
            label = UNION_LABELS.get(frozenset(tags), ("kind", key))[0]
            return label, key, tags
    return None


def _message(e, model, prefix):
    key, desc, holder, ann = _walk(model, e["loc"])
    key = ".".join(k for k in (prefix, key) if k)
    kind, ctx = e["type"], e.get("ctx") or {}
    got = e.get("input")
    got_s = "" if isinstance(got, dict) or kind == "missing" else f" (got {got!r})"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        label, tag_key, tags = _union_kinds(ann) or ("kind", str(ctx.get("discriminator", "type")).strip("'"),
                                                     re.findall(r"'([^']*)'", str(ctx.get("expected_tags", ""))))
        if kind == "union_tag_invalid":
            return f"{key}.{tag_key}", f"unknown {label} {ctx.get('tag')!r}", ", ".join(tags)
        return key, f"needs a {tag_key!r}: the {label}", ", ".join(tags)
    if kind == "model_attributes_type" or kind == "model_type":
        return key, f"must be a table{got_s}", None
    if kind == "extra_forbidden":
        return key, "unknown key", "keys of this table: " + ", ".join(getattr(holder, "model_fields", ()))
    return key, e["msg"].replace("Value error, ", "") + got_s, desc


def validate(model, data, prefix: str = "", file=None, context: dict | None = None):
    """``model.model_validate(data)`` with every problem reported as one ``CaseError``."""
    try:
        return model.model_validate(data, context=context)
    except ValidationError as err:
        found = [_message(e, model, prefix) for e in err.errors()]
        found = list(dict.fromkeys(found))  # (a union may report the same problem twice)
        if len(found) == 1:
            key, msg, allowed_ = found[0]
            raise CaseError(file, key, msg + (f" (allowed: {allowed_})" if allowed_ else "")) from None
        lines = [f"[{k}] {m}" + (f" (allowed: {a})" if a else "") for k, m, a in found]
        raise CaseError(file, found[0][0], "several invalid values:\n  " + "\n  ".join(lines)) from None



def resolve_path(name: str, case_file) -> str:
    """The one rule for paths inside a case file: absolute, or relative to the case file's folder
    (the working directory for a case without a file)."""
    p = Path(name).expanduser()
    if p.is_absolute() or case_file is None:
        return str(p)
    return str(Path(case_file).resolve().parent / p)


def context_file(info):
    """The case file of a validation (``validate(..., context={"file": ...})``), or None."""
    return (info.context or {}).get("file") if info is not None else None


def read_text(path, key: str = "file", what: str = "a UTF-8 text file") -> str:
    """The text of an input file: UTF-8, a byte-order mark (as spreadsheet programs write it)
    stripped; ``CaseError`` naming the file for a missing, unreadable or non-UTF-8 one."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CaseError(str(path), key, "file not found", what) from None
    except OSError as err:
        raise CaseError(str(path), key, f"cannot be read: {err.strerror or err}", what) from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise CaseError(str(path), key, f"not UTF-8 text: byte 0x{raw[err.start]:02x} on line {line} "
                        "(save the file as UTF-8)", what) from None


def read_toml(path) -> tuple[str, dict]:
    """(file name, parsed table) of a TOML input file; CaseError if missing or malformed."""
    path = Path(path)
    file = str(path)
    if not path.is_file():
        raise CaseError(file, "file", "case file not found", "an existing TOML file")
    text = read_text(path, "toml", "a UTF-8 TOML file")
    try:
        return file, tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise CaseError(file, "toml", f"not valid TOML: {err}") from None

