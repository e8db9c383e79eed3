"""Real variables whose values live in arrays the slave shares with its native FMI layer.

A co-simulation step reads and writes the same few vector variables every time (the plant's
``X, Xdot, F, Xddot``, its input ``T``; the controller's inputs and ``T, z, m``). The FMUs'
native layer (``fmu_loader``) serves such a ``fmi2GetReal`` / ``fmi2SetReal`` in C, straight
from memory, without entering Python, when the slave declares where the values are:

* the slave keeps each such vector as a :class:`SharedVector`, a view of cells of one or
  more ``array.array("d")`` -- typically the buffer its core's compiled kernel works on, so
  a value the layer writes is what the kernel reads, and what the kernel writes is what the
  layer reads;
* the slave class names these attributes with :class:`SharedAttribute` (assigning a list to
  one copies the values into its cells, so no code can replace the cells the layer reads);
* its method ``fmi_shared_reals()`` returns a :class:`SharedReals` (:func:`declare`), or
  ``None`` when nothing is to be served natively (e.g. before its core exists). The layer
  asks for it every time the instance enters stepping mode (``fmi2ExitInitializationMode``,
  ``fmi2SetFMUstate``) and serves the declared variables natively only while stepping;
  before that, and for any request with another variable, the slave's ``get_real`` /
  ``set_real`` run as before, on the same cells.

Two refinements keep a direct feedthrough right: an input can *invalidate* (a write that
changes its value sets a ``stale`` cell to 1), and an output can need a *refresh* (a read
while ``stale`` is set first calls a C function ``int f(double *)`` on a buffer, which
clears ``stale``). The plant's torque invalidates its acceleration ``Xddot``, which the
kernel ``acc`` refreshes. The Python side does the same: :class:`SharedVector` marks
``stale`` on a changing write, and the slave's getter computes what the refresh would.

The arrays are pinned while the layer uses them (it holds a ``memoryview`` of each, so they
cannot be resized); values are read and written as C doubles.
"""
from __future__ import annotations

import array

READ, WRITE, INVALIDATES, REFRESH = 1, 2, 4, 8
"""Flags of a shared variable (the layer's ``S_*``)."""


class SharedVector:
    """A list-like view of ``n`` cells ``(array, index)`` of ``array.array("d")`` arrays.

    Parameters
    ----------
    cells : sequence of (array.array, int)
        Where entry ``i`` lives.
    stale : (array.array, int), optional
        A cell set to 1.0 when a write changes an entry (see the module's text).
    """

    __slots__ = ("cells", "stale")

    def __init__(self, cells, stale=None):
        self.cells = tuple(cells)
        for a, k in self.cells:
            if getattr(a, "typecode", None) != "d" or not 0 <= k < len(a):
                raise ValueError(f"a cell must be an index into an array.array('d'), not {k}")
        self.stale = stale

    @classmethod
    def of(cls, buffer, start: int, n: int, stale=None) -> "SharedVector":
        """The view of ``buffer[start:start + n]``."""
        return cls([(buffer, start + i) for i in range(n)], stale)

    def __len__(self) -> int:
        return len(self.cells)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [a[k] for a, k in self.cells[i]]
        a, k = self.cells[i]
        return a[k]

    def __setitem__(self, i, value) -> None:
        if isinstance(i, slice):
            cells = self.cells[i]
            values = list(value)
            if len(values) != len(cells):
                raise ValueError(f"{len(values)} values for {len(cells)} entries")
            for j, v in zip(range(len(self.cells))[i], values):
                self[j] = v
            return
        a, k = self.cells[i]
        value = float(value)
        if self.stale is None:
            a[k] = value
        elif not a[k] == value:  # a change (or NaN) invalidates what depends on it
            a[k] = value
            s, j = self.stale
            s[j] = 1.0

    def __iter__(self):
        return (a[k] for a, k in self.cells)

    def tolist(self) -> list:
        return [a[k] for a, k in self.cells]

    def __eq__(self, other):
        try:
            return len(other) == len(self) and all(x == y for x, y in zip(self, other))
        except TypeError:
            return NotImplemented

    def __repr__(self) -> str:
        return f"SharedVector({self.tolist()})"


class SharedAttribute:
    """A slave attribute that is a :class:`SharedVector`: ``slave.X`` gives the view,
    ``slave.X = values`` copies the values into its cells. :func:`bind` sets the view."""

    def __set_name__(self, owner, name):
        self.name, self.slot = name, f"_shared_{name}"

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        try:
            return obj.__dict__[self.slot]
        except KeyError:
            raise AttributeError(f"{type(obj).__name__}.{self.name} is not bound to cells "
                                 f"(fmu_common.shared.bind)") from None

    def __set__(self, obj, values):
        self.__get__(obj)[:] = values


def bind(slave, name: str, view: SharedVector) -> SharedVector:
    """Make ``view`` the cells of the :class:`SharedAttribute` ``name`` of ``slave``."""
    if not isinstance(getattr(type(slave), name, None), SharedAttribute):
        raise TypeError(f"{type(slave).__name__}.{name} is not a SharedAttribute")
    slave.__dict__[f"_shared_{name}"] = view
    return view


class SharedReals:
    """What a slave declares to its native FMI layer (see the module's text).

    Parameters
    ----------
    entries : list of (int, array.array, int, int)
        ``(value reference, array, index, flags)``.
    refresh : (int, array.array) or None
        The address of a C function ``int f(double *)`` and the array it is called on.
    stale : (array.array, int) or None
        The cell that ``INVALIDATES`` writes set and ``REFRESH`` reads test.
    keep : object
        Whatever must stay alive while the layer uses the declaration (the library that
        holds ``refresh``).
    """

    def __init__(self, entries, refresh=None, stale=None, keep=None):
        self.entries, self.refresh, self.stale, self.keep = list(entries), refresh, stale, keep
        flags = 0
        for _, _, _, f in self.entries:
            flags |= f
        if flags & INVALIDATES and stale is None:
            raise ValueError("an invalidating entry needs a stale cell")
        if flags & REFRESH and (refresh is None or stale is None):
            raise ValueError("an entry that needs a refresh needs a refresh function and a stale cell")

    def for_layer(self) -> tuple:
        """``(pins, [(vr, address, flags)], refresh address, its argument's address, stale
        cell's address)``: the plain values the layer copies (addresses as ints, 0: none);
        ``pins`` holds a memoryview of every array (they cannot be resized while it lives)
        and :attr:`keep`."""
        arrays = {}
        for _, a, _, _ in self.entries:
            arrays[id(a)] = a
        if self.refresh is not None:
            arrays[id(self.refresh[1])] = self.refresh[1]
        if self.stale is not None:
            arrays[id(self.stale[0])] = self.stale[0]
        pins = tuple(memoryview(a) for a in arrays.values()) + (self.keep,)

        def address(a, k):
            return a.buffer_info()[0] + 8 * k

        entries = [(int(vr), address(a, k), int(f)) for vr, a, k, f in self.entries]
        refresh = (int(self.refresh[0]), address(self.refresh[1], 0)) if self.refresh else (0, 0)
        stale = address(*self.stale) if self.stale is not None else 0
        return pins, entries, refresh[0], refresh[1], stale


def declare(slave, read=(), write=(), invalidating=(), refreshed=(), refresh=None, stale=None,
            keep=None, views=None) -> SharedReals:
    """The :class:`SharedReals` of ``slave``'s vector variables ``name[1] .. name[n]``.

    Parameters
    ----------
    slave : pythonfmu.Fmi2Slave
        Its variables registered, each named vector a :class:`SharedAttribute` bound to cells.
    read, write : iterable of str
        Vectors the layer may read, and write (an input is usually both).
    invalidating : iterable of str
        Written vectors whose change sets ``stale`` (their views must have that stale cell).
    refreshed : iterable of str
        Read vectors that need ``refresh`` while ``stale`` is set.
    refresh : (int, array.array), optional
        Address of the C function and the array it takes.
    stale : (array.array, int), optional
    keep : object, optional
        Kept alive with the declaration (e.g. the library of ``refresh``).
    views : dict, optional
        ``{name: SharedVector}`` for vectors that are not a :class:`SharedAttribute` of the
        slave (an output whose Python getter computes it, say).
    """
    read, write = set(read), set(write)
    invalidating, refreshed = set(invalidating), set(refreshed)
    by_name = {var.name: vr for vr, var in slave.vars.items()}
    entries = []
    for name in sorted(read | write):
        view = (views or {}).get(name) or getattr(slave, name)
        for i, (a, k) in enumerate(view.cells):
            vr = by_name.get(f"{name}[{i + 1}]")
            if vr is None:
                raise KeyError(f"{type(slave).__name__} has no variable {name}[{i + 1}]")
            flags = (READ if name in read else 0) | (WRITE if name in write else 0)
            flags |= (INVALIDATES if name in invalidating else 0) | (REFRESH if name in refreshed else 0)
            entries.append((vr, a, k, flags))
    return SharedReals(entries, refresh=refresh, stale=stale, keep=keep)


def new_array(n: int) -> array.array:
    """``n`` zeroed doubles."""
    return array.array("d", bytes(8 * n))
