"""A small CDR (XCDR1, as ROS 2 / Fast DDS write it) decoder driven by ``ros2msg`` definitions.

Built from the schema text stored in the recording, so it decodes any ROS 2 message, not only the
contract's; ~10x faster than a generic dynamic decoder for our small messages. Numeric arrays come
back as NumPy arrays, nested messages as light objects with attribute access.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np

from .definitions import SEPARATOR
from .errors import McapError

_PRIM: dict[str, tuple[str, int]] = {
    "bool": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "uint8": ("B", 1), "int8": ("b", 1),
    "int16": ("h", 2), "uint16": ("H", 2), "int32": ("i", 4), "uint32": ("I", 4), "int64": ("q", 8),
    "uint64": ("Q", 8), "float32": ("f", 4), "float64": ("d", 8),
}
_BUILTIN = {"builtin_interfaces/Time": [("int32", "sec"), ("uint32", "nanosec")],
            "builtin_interfaces/Duration": [("int32", "sec"), ("uint32", "nanosec")]}


class CdrError(McapError):
    """A message does not match its schema (short or malformed payload)."""


def _norm(name: str) -> str:
    parts = name.strip().split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) >= 2 else name.strip()


def parse_definition(schema_name: str, text: str) -> dict[str, list[tuple[str, str]]]:
    """{``pkg/Type``: [(field type, field name), ...]} for the root and every ``MSG:`` section."""
    out: dict[str, list[tuple[str, str]]] = {}
    current = _norm(schema_name)
    fields: list[tuple[str, str]] = []
    for raw in text.splitlines():
        if raw.strip() == SEPARATOR:
            out[current] = fields
            current, fields = "", []
            continue
        if raw.startswith("MSG: "):
            current = _norm(raw[5:])
            continue
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue  # constant
        typ, name = parts[0], parts[1]
        fields.append((typ, name))
    out[current] = fields
    return out


class Message:
    """A decoded message: attributes named as the fields (``__slots__`` lists them)."""

    __slots__: tuple[str, ...] = ()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{s}={getattr(self, s)!r}' for s in self.__slots__)})"


def make_decoder(schema_name: str, text: str) -> Callable[[bytes], Any]:
    """A function CDR bytes -> message object for `schema_name` defined by `text` (complete ros2msg)."""
    defs = parse_definition(schema_name, text)
    defs.update({k: v for k, v in _BUILTIN.items() if k not in defs})
    classes: dict[str, Any] = {}

    def resolve(typ: str, pkg: str) -> str:
        if typ == "Header":
            return "std_msgs/Header"
        return _norm(typ) if "/" in typ else f"{pkg}/{typ}"

    def cls_for(t: str) -> Any:
        if t not in classes:
            names = tuple(n for _, n in defs[t])
            classes[t] = type(t.split("/")[-1], (Message,), {"__slots__": names})
        return classes[t]

    def reader(t: str) -> Callable[[memoryview, int, str], tuple[Any, int]]:
        if t not in defs:
            raise CdrError(f"schema {schema_name!r}: no definition for nested type {t!r}")
        pkg = t.split("/")[0]
        steps: list[tuple[str, Callable[[memoryview, int, str], tuple[Any, int]]]] = []
        for typ, name in defs[t]:
            steps.append((name, field_reader(typ, pkg)))
        klass = cls_for(t)

        def read(buf: memoryview, off: int, e: str) -> tuple[Any, int]:
            obj = klass.__new__(klass)
            for name, fn in steps:
                val, off = fn(buf, off, e)
                setattr(obj, name, val)
            return obj, off

        return read

    cache: dict[str, Callable[[memoryview, int, str], tuple[Any, int]]] = {}

    def nested(t: str) -> Callable[[memoryview, int, str], tuple[Any, int]]:
        def read(buf: memoryview, off: int, e: str) -> tuple[Any, int]:
            fn = cache.get(t)
            if fn is None:
                fn = cache[t] = reader(t)
            return fn(buf, off, e)

        return read

    def field_reader(typ: str, pkg: str) -> Callable[[memoryview, int, str], tuple[Any, int]]:
        base, arr = typ, None
        if "[" in typ:
            base, rest = typ.split("[", 1)
            rest = rest.rstrip("]")
            arr = -1 if rest == "" or rest.startswith("<=") else int(rest)
        one: Callable[[memoryview, int, str], tuple[Any, int]]
        if base.startswith("string") or base.startswith("wstring"):
            def read_str(buf: memoryview, off: int, e: str) -> tuple[Any, int]:
                off += -(off - 4) % 4
                (n,) = struct.unpack_from(e + "I", buf, off)
                off += 4
                s = bytes(buf[off:off + n - 1]).decode("utf-8", "replace") if n else ""
                return s, off + n

            one = read_str
        elif base in _PRIM:
            code, size = _PRIM[base]

            def read_prim(buf: memoryview, off: int, e: str) -> tuple[Any, int]:
                off += -(off - 4) % size
                return struct.unpack_from(e + code, buf, off)[0], off + size

            one = read_prim

            if arr is not None:
                dtype = np.dtype(code)

                def many(buf: memoryview, off: int, e: str, size: int = size, count: int = arr) -> tuple[Any, int]:
                    if count < 0:
                        off += -(off - 4) % 4
                        (count,) = struct.unpack_from(e + "I", buf, off)
                        off += 4
                    if count:
                        off += -(off - 4) % size
                    end = off + count * size
                    if end > len(buf):
                        raise CdrError(f"{schema_name}: array of {count} runs past the end ({len(buf)} bytes)")
                    a = np.frombuffer(buf, dtype.newbyteorder("<" if e == "<" else ">"), count, off)
                    return (a.astype(bool) if base == "bool" else a), end

                return many
        else:
            one = nested(resolve(base, pkg))
        if arr is None:
            return one

        def seq(buf: memoryview, off: int, e: str, count: int = arr) -> tuple[Any, int]:
            if count < 0:
                off += -(off - 4) % 4
                (count,) = struct.unpack_from(e + "I", buf, off)
                off += 4
            out = []
            for _ in range(count):
                v, off = one(buf, off, e)
                out.append(v)
            return out, off

        return seq

    root = reader(_norm(schema_name))

    def decode(data: bytes) -> Any:
        buf = memoryview(data)
        if len(buf) < 4:
            raise CdrError(f"{schema_name}: {len(buf)}-byte payload has no CDR header")
        e = "<" if buf[1] & 1 else ">"
        try:
            return root(buf, 4, e)[0]
        except struct.error as exc:
            raise CdrError(f"{schema_name}: payload of {len(buf)} bytes does not match the schema ({exc})") from None

    return decode
