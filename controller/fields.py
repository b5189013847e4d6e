"""Scenario fields as data: one ``Field`` per line, from which defaults, checks and the field
reference (docs/scenario.md) all come, so the three cannot disagree.

A field's value is checked by its ``Type`` and its bounds (``gt``, ``ge``, ``lt``, ``le``,
applied to every number a list holds); what involves several fields (sim.h < controller.Tp) is
checked by ``Scenario.validate``. Every problem is a ValueError whose one line starts with the
field's path.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()  # a field without a default: the table that holds it must give it


@dataclass(frozen=True)
class SameAs:
    """A default that is another field's value: of the same table (min_jerk's start = offset),
    or of another section when dotted (model.l1 = plant.l1)."""
    name: str


@dataclass(frozen=True)
class Type:
    name: str                                       # as docs/scenario.md shows it
    check: Callable[[str, Any, Field], None]


@dataclass(frozen=True)
class Field:
    section: str            # "controller", "reference", "disturbances.components.NAME", ...
    name: str
    type: Type
    unit: str | None        # None where no unit applies (text, counts); "1" for a pure number
    default: Any
    description: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple | None = None
    inf_ok: bool = False                    # +inf is a value (u_max: no saturation)
    kinds: tuple[str, ...] | None = None    # in a table chosen by its kind: the kinds that take it
    by_law: Mapping[str, Any] = field(default_factory=dict)  # controller.law -> its own default here
    problem: Callable[[Any], str | None] | None = None  # a check of its own (the plant FMU's bounds)
    bounds_doc: str | None = None           # how the docs show the bounds ``problem`` checks

    @property
    def path(self) -> str:
        return f"{self.section}.{self.name}"

    def default_for(self, law: str | None = None) -> Any:
        return self.by_law.get(law, self.default) if law is not None else self.default

    def check(self, path: str, value) -> None:
        self.type.check(path, value, self)

    def bounds_text(self) -> str:
        """The bounds as docs/scenario.md shows them: "> 0, < 0.5", "one of a, b", ""."""
        if self.bounds_doc is not None:
            return self.bounds_doc
        if self.choices is not None:
            return "one of " + ", ".join(_show(c) for c in self.choices)
        parts = [f"{op} {_show(x)}" for op, x in (("≥", self.ge), (">", self.gt), ("<", self.lt), ("≤", self.le))
                 if x is not None]
        if self.inf_ok:
            parts.append("inf allowed")
        return ", ".join(parts)


def _show(x) -> str:
    if isinstance(x, str):
        return f'"{x}"'
    if isinstance(x, int) and not isinstance(x, bool):
        return str(x)
    return f"{x:.16g}"


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _bounds(path: str, v, f: Field) -> None:
    op = None
    if f.gt is not None and not v > f.gt:
        op, bound = ">", f.gt
    elif f.ge is not None and not v >= f.ge:
        op, bound = ">=", f.ge
    elif f.lt is not None and not v < f.lt:
        op, bound = "<", f.lt
    elif f.le is not None and not v <= f.le:
        op, bound = "<=", f.le
    if op is not None:
        raise ValueError(f"{path}: {v!r} must be {op} {_show(bound)}")
    if f.problem is not None:
        problem = f.problem(v)
        if problem:
            raise ValueError(f"{path}: {v!r} {problem}")


def _finite(path: str, v, f: Field) -> None:
    # an int beyond float range would pass every comparison and overflow later, in float()
    if isinstance(v, int) and abs(v) > sys.float_info.max:
        raise ValueError(f"{path}: a whole number of {v.bit_length()} bits is out of range")
    if isinstance(v, float) and not math.isfinite(v) and not (f.inf_ok and v == math.inf):
        raise ValueError(f"{path}: {v!r} is not finite")


def _number(path: str, v, f: Field) -> None:
    if not _is_number(v):
        raise ValueError(f"{path}: expected a number, got {v!r}")
    _finite(path, v, f)
    _bounds(path, v, f)


def _whole(path: str, v, f: Field) -> None:
    if not _is_number(v):
        raise ValueError(f"{path}: expected a number, got {v!r}")
    _finite(path, v, f)
    if int(v) != v:
        raise ValueError(f"{path}: expected a whole number, got {v!r}")
    _bounds(path, v, f)


def _choice(path: str, v, f: Field) -> None:
    options = f.choices or ()
    if not isinstance(v, str) or v not in options:
        raise ValueError(f"{path}: {v!r} is not one of {', '.join(options)}")


def _text(path: str, v, f: Field) -> None:
    if not isinstance(v, str):
        raise ValueError(f"{path}: expected a file name, got {v!r}")


def _number_table(path: str, v, f: Field) -> None:
    for k, x in table(path, v).items():
        _number(f"{path}.{k}", x, f)


def _numbers(n: int | None) -> Callable[[str, Any, Field], None]:
    def check(path: str, v, f: Field) -> None:
        if not isinstance(v, list) or (n is not None and len(v) != n):
            raise ValueError(f"{path}: expected a list of {n or 'some'} numbers, got {v!r}")
        for i, x in enumerate(v):
            _number(f"{path}[{i}]", x, f)
    return check


def _q0(path: str, v, f: Field) -> None:
    if isinstance(v, str) and v == "auto":
        return
    if isinstance(v, list):
        if len(v) != 2:
            raise ValueError(f"{path}: expected a number, [q0_1, q0_2] or \"auto\", got {v!r}")
        for i, x in enumerate(v):
            _number(f"{path}[{i}]", x, f)
    elif isinstance(v, str):
        raise ValueError(f"{path}: expected a number, [q0_1, q0_2] or \"auto\", got {v!r}")
    else:
        _number(path, v, f)


def rows(columns: tuple[str, ...], joint_column: int) -> Type:
    """A list of rows of len(columns) numbers, one column of which names a joint (1 or 2)."""
    n = len(columns)

    def check(path: str, v, f: Field) -> None:
        if not isinstance(v, list) or any(not isinstance(r, list) or len(r) != n for r in v):
            raise ValueError(f"{path}: expected a list of [{n} numbers] rows, got {v!r}")
        for j, r in enumerate(v):
            for k, x in enumerate(r):
                if not _is_number(x):
                    raise ValueError(f"{path}[{j}][{k}]: expected a number, got {x!r}")
                _finite(f"{path}[{j}][{k}]", x, f)
            if r[joint_column] not in (1, 2):
                raise ValueError(f"{path}[{j}][{joint_column}]: joint {r[joint_column]!r} is not 1 or 2")
    return Type(f"rows [{', '.join(columns)}]", check)


def _joints(path: str, v, f: Field) -> None:
    if not isinstance(v, list) or not v or any(isinstance(j, bool) or j not in (1, 2) for j in v) \
            or len(set(v)) != len(v):
        raise ValueError(f"{path}: expected [1], [2] or [1, 2], got {v!r}")


def _direction(path: str, v, f: Field) -> None:
    _numbers(2)(path, v, f)
    if v[0] == 0 and v[1] == 0:
        raise ValueError(f"{path}: [0, 0] has no direction")


def _names(path: str, v, f: Field) -> None:
    table(path, v)
    for key, name in v.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"{path}.{key}: expected a variable name, got {name!r}")


def _values(path: str, v, f: Field) -> None:
    table(path, v)
    for key, x in v.items():
        if not isinstance(x, int | float):  # bool is an int: a Boolean parameter
            raise ValueError(f"{path}.{key}: expected a number or true/false, got {x!r}")
        if isinstance(x, float) and not math.isfinite(x):
            raise ValueError(f"{path}.{key}: {x!r} is not finite")


def _triples(path: str, v, f: Field) -> None:
    if not isinstance(v, list) or not v:
        raise ValueError(f"{path}: expected [[amplitude, omega, phase], ...], got {v!r}")
    for j, r in enumerate(v):
        _numbers(3)(f"{path}[{j}]", r, f)


NUMBER = Type("number", _number)
WHOLE = Type("whole number", _whole)
CHOICE = Type("text", _choice)
FILE = Type("file name", _text)
PAIR = Type("[number, number]", _numbers(2))
NUMBERS = Type("list of numbers", _numbers(None))
NUMBER_TABLE = Type("table of numbers", _number_table)
Q0 = Type('number, [number, number] or "auto"', _q0)
JOINTS = Type("list of joints", _joints)
DIRECTION = Type("[x, z], not both 0", _direction)
NAMES = Type("table of names", _names)
VALUES = Type("table of values", _values)
TRIPLES = Type("rows [amplitude, omega, phase]", _triples)


def index(fields: tuple[Field, ...]) -> dict[str, dict[str, Field]]:
    """section -> name -> Field, in table order."""
    out: dict[str, dict[str, Field]] = {}
    for f in fields:
        out.setdefault(f.section, {})[f.name] = f
    return out


def table(path: str, value) -> dict:
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a table, got {value!r}")
    return value


def refuse_unknown(path: str, values: dict, fields: Mapping[str, Field]) -> None:
    unknown = sorted(set(values) - set(fields), key=str)
    if unknown:
        raise ValueError(f"{path}.{unknown[0]}: unknown field (known: {', '.join(fields)})")


def check_fields(path: str, values: dict, fields: Mapping[str, Field], *, complete: bool) -> None:
    """Refuse unknown keys and bad values; with ``complete`` every field must be there."""
    refuse_unknown(path, values, fields)
    for name, f in fields.items():
        if name in values:
            f.check(f"{path}.{name}", values[name])
        elif complete:
            raise ValueError(f"{path}.{name}: missing")


def check_kinded(path: str, values, fields: Mapping[str, Field], *, ignore: tuple[str, ...] = ()) -> str:
    """A table whose ``kind`` chooses its other fields (a reference, a disturbance component):
    refuses what that kind does not take or lacks, and returns the kind."""
    values = table(path, values)
    kind_field = fields["kind"]
    kind = values.get("kind", kind_field.default)
    if kind is REQUIRED:
        raise ValueError(f"{path}.kind: missing (one of {', '.join(kind_field.choices or ())})")
    kind_field.check(f"{path}.kind", kind)
    own = {n: f for n, f in fields.items() if n != "kind" and f.kinds is not None and kind in f.kinds}
    unknown = sorted(set(values) - set(own) - {"kind", *ignore}, key=str)
    if unknown:
        raise ValueError(f"{path}.{unknown[0]}: unknown field for kind {kind!r} (known: {', '.join(sorted(own))})")
    for name, f in own.items():
        if name in values:
            f.check(f"{path}.{name}", values[name])
        elif f.default is REQUIRED:
            raise ValueError(f"{path}.{name}: missing (kind {kind!r} needs it)")
    return kind


def kinded_defaults(values: dict, fields: Mapping[str, Field]) -> dict:
    """The fields a valid kinded table leaves out, at their defaults."""
    kind = values.get("kind", fields["kind"].default)

    def value(name: str):
        if name in values:
            return values[name]
        d = fields[name].default
        return value(d.name) if isinstance(d, SameAs) else d
    out = {} if "kind" in values else {"kind": kind}
    out.update((name, value(name)) for name, f in fields.items()
               if f.kinds is not None and kind in f.kinds and name not in values)
    return out
