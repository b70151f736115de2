"""Named records for the kernels: constants and state with named float fields, from one list of names.

A `Record` is built once per use (a controller's constants, an estimator's filter state) with every value
coerced to a float there, so that the kernels see one type and need no retry. The compiled kernels take it as a
flat float array and read it by name through the record's structured dtype (``view_k(R, dtype)``: a view, no
copy; passing a float array costs the least of any argument, a namedtuple ten times more); the plain-Python copy
takes one object with the fields as attributes (Python floats: NumPy scalars would make every operation slower).
Kernel code reads either as ``r = view_k(R, DTYPE)`` then ``r.name``, and writes ``r.name = value``; Python code
reads and writes ``Record.fields_of(R)[name]``.

A field may be a vector (``"P:10"``): ``r.P[i]``, stored in place. `Record.offsets` gives each field's index in
the flat array, for callers that fill one by position.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np


class _Plain:
    """The plain-Python copy's record: attributes named by the record's fields (`Record.plain`); it iterates
    as its flat floats, as the compiled copy's array does."""

    __slots__: tuple[str, ...] = ()
    _record: Record

    def __getitem__(self, name: str) -> Any:
        return getattr(self, name)

    def __setitem__(self, name: str, value: Any) -> None:
        setattr(self, name, value)

    def __iter__(self) -> Iterator[float]:
        for n, s in self._record.shapes.items():
            v = getattr(self, n)
            if s:
                yield from v
            else:
                yield v

    def __len__(self) -> int:
        return self._record.size

    def __reduce__(self) -> tuple:
        r = self._record
        return _rebuild, (r.name, r.fields_spec, tuple(self))


RECORDS: dict[str, Record] = {}
"""Every record by name (what a pickled plain record is rebuilt from)."""
_BY_DTYPE: dict[np.dtype, Record] = {}
_SNAPSHOTS: dict[int, tuple[np.ndarray, Any]] = {}
"""The plain-Python copy's views of constant records' arrays, by the array's id (the array kept: its id is not
reused while it is here)."""
SNAPSHOTS_KEPT = 16


def _rebuild(name: str, spec: tuple[str, ...], flat: tuple) -> _Plain:
    rec = RECORDS.get(name)
    if rec is None or rec.fields_spec != spec:
        rec = Record(name, spec)
    return rec.new(True, flat)  # type: ignore[no-any-return]


class Record:
    """A record type: `fields` ("name" or "name:n" for a vector of n floats), in order."""

    def __init__(self, name: str, fields: str | Sequence[str], constant: bool = False) -> None:
        """`constant`: a record its kernels only read (parameters), which the plain-Python copy may read from a
        snapshot of the array's floats (`view_k`)."""
        spec = tuple(fields.split()) if isinstance(fields, str) else tuple(fields)
        self.name = name
        self.constant = constant
        self.fields_spec = spec
        self.shapes: dict[str, int] = {}
        for f in spec:
            n, _, size = f.partition(":")
            if not n.isidentifier() or n in self.shapes:
                raise ValueError(f"record {name}: field {f!r} is not a new identifier")
            self.shapes[n] = int(size) if size else 0
        self.fields = tuple(self.shapes)
        self.dtype = np.dtype([(n, np.float64, (s,)) if s else (n, np.float64) for n, s in self.shapes.items()],
                              align=True)
        self.size = sum(max(s, 1) for s in self.shapes.values())
        """How many floats a record holds (its length as a flat float array)."""
        self.offsets: dict[str, int] = {}
        i = 0
        for n, s in self.shapes.items():
            self.offsets[n] = i
            i += max(s, 1)
        self.plain = type(name, (_Plain,), {"__slots__": self.fields, "_record": self})
        RECORDS[name] = self
        _BY_DTYPE[self.dtype] = self

    def new(self, plain: bool, values: Mapping[str, Any] | Sequence[Any] | np.ndarray | None = None,
            **kw: Any) -> Any:
        """A record (a flat float array, or for the plain-Python copy a `plain` object), every field from `values`
        (by name; or the flat floats in order) or `kw`, as floats; a field not given is 0.0 (`nan` fields NaN)."""
        flat = np.zeros(self.size)
        if isinstance(values, Mapping):
            kw = {**values, **kw}
        elif values is not None:
            if len(values) != self.size:
                raise ValueError(f"record {self.name}: {len(values)} values for its {self.size} floats")
            flat[:] = [float(v) for v in values]
        unknown = set(kw) - set(self.fields)
        if unknown:
            raise ValueError(f"record {self.name} has no field {', '.join(sorted(unknown))}")
        for n, v in kw.items():
            i, s = self.offsets[n], self.shapes[n]
            if s:
                flat[i:i + s] = [float(x) for x in v]
            else:
                flat[i] = float(v)
        if not plain:
            return flat
        obj = self.plain()
        for n, s in self.shapes.items():
            i = self.offsets[n]
            setattr(obj, n, flat[i:i + s].tolist() if s else float(flat[i]))
        return obj

    def fields_of(self, rec: Any) -> Any:
        """The record's fields by name (``f[name]``, read and written in place) for either copy's container."""
        return rec.view(self.dtype)[0] if isinstance(rec, np.ndarray) else rec

    def values(self, rec: Any) -> tuple[float, ...]:
        """The record's flat floats, as Python floats."""
        return tuple(rec.tolist()) if isinstance(rec, np.ndarray) else tuple(rec)

    def convert(self, rec: Any, plain: bool) -> Any:
        """`rec` (either copy's container, or its flat floats) as the container of the copy `plain`."""
        if isinstance(rec, _Plain) == plain and (plain or isinstance(rec, np.ndarray)):
            return rec
        return self.new(plain, self.values(rec))


def view_k(R: Any, dtype: np.dtype) -> Any:
    """A record's fields by name in a kernel: a float array viewed as the record `dtype` (the plain-Python copy's
    plant parameters: a `np.record`), a record as itself (the plain-Python copy's own records, and in the compiled
    kernels a record a caller has viewed already: a kernel views its arguments once and hands the view on, which
    costs nothing, where a view per call costs several times the field reads). The compiled kernels take
    `register_jit`'s overload of it."""
    if isinstance(R, np.ndarray):  # its first floats: the plant's parameters are followed by the pulses
        rec = _BY_DTYPE.get(dtype)
        if rec is not None and rec.constant:  # the floats as Python floats, once per array
            hit = _SNAPSHOTS.get(id(R))
            if hit is not None and hit[0] is R:
                return hit[1]
            view = rec.new(True, R[:rec.size])
            if len(_SNAPSHOTS) >= SNAPSHOTS_KEPT:
                del _SNAPSHOTS[next(iter(_SNAPSHOTS))]
            _SNAPSHOTS[id(R)] = (R, view)
            return view
        return R[:dtype.itemsize // R.itemsize].view(dtype).view(np.recarray)[0]
    return R


class _NoScipy:
    """An import finder that refuses SciPy to one thread (`import_numba`)."""

    def __init__(self) -> None:
        self.thread = threading.get_ident()

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if (name == "scipy" or name.startswith("scipy.")) and threading.get_ident() == self.thread:
            raise ImportError(f"{name}: not imported while numba probes for a BLAS (absorber_ros: no kernel uses one)")


def import_numba() -> None:
    """Import numba with its array support, without SciPy. numba's `numba.np.arraymath` probes for a BLAS at its
    import by importing ``scipy.linalg`` (0.3 s of CPU, a quarter of what numba costs a process that loads the
    kernels; measured), and no kernel calls BLAS (no ``np.dot``, ``@`` or ``np.linalg``). Only that probe goes
    without: a ``np.dot`` in a user's own njit function later imports SciPy as usual. No-op once numba's array
    support is loaded, and where ``scipy.linalg`` already is (the import finds it without asking the finder)."""
    if "numba.np.arraymath" in sys.modules:
        return
    finder = _NoScipy()
    sys.meta_path.insert(0, finder)
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        sys.meta_path.remove(finder)


_registered = False


def register_jit() -> None:
    """Give numba `view_k` (before a compiled copy compiles): a float array's data as the record, a record as
    itself. The array must hold at least the record's floats (the callers' records are built so)."""
    global _registered
    if _registered:
        return
    import_numba()
    from numba.core import types
    from numba.extending import intrinsic, overload

    @intrinsic
    def as_record(typingctx, arr, dtype):  # type: ignore[no-untyped-def]
        """The array's data as the record `dtype` (numba's record is a pointer to its bytes): no view array, no
        reference count (``R.view(dtype)[0]`` costs five times the field reads it serves)."""
        sig = dtype.dtype(arr, dtype)

        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            ary = context.make_array(sig.args[0])(context, builder, args[0])
            return builder.bitcast(ary.data, context.get_value_type(sig.return_type))

        return sig, codegen

    @overload(view_k, inline="always")
    def _view(R, dtype):  # type: ignore[no-untyped-def]
        if isinstance(R, types.Array):
            return lambda R, dtype: as_record(R, dtype)
        return lambda R, dtype: R

    _registered = True
