"""A small subset of Python translated into C, statement for statement.

The controller's per-sample kernel (:mod:`lic_controller.step_kernel`) is written once in
this subset: CPython runs it as it is, and :func:`translate` turns the same syntax tree into
a C function that does the same IEEE double operations in the same order (every binary
operation parenthesised as the tree is), so that compiled without ``-ffast-math`` and
with ``-ffp-contract=off`` both give identical results.

The subset, for a function whose arguments are flat arrays of doubles (``double *`` in C;
in Python anything indexable by an int, e.g. a ``memoryview`` cast to ``"d"``):

* statements: ``name = expr``, ``array[index] = expr``, ``name += expr`` (``-=``, ``*=``),
  ``if`` / ``elif`` / ``else``, ``for name in range(expr):`` (no ``else``), ``break``,
  ``return expr`` (an int), docstrings and ``pass``;
* expressions: int and finite float constants, names, ``array[index]``, ``+ - * /``,
  unary ``-``, one comparison (``< <= > >= == !=``), ``and`` / ``or`` / ``not``,
  ``int(x)`` (truncation toward zero), ``abs(x)``;
* types: a local is an ``int`` when every value assigned to it is an int expression (an int
  constant, ``int(...)``, a loop variable, ``+ - *`` of int expressions); otherwise a
  ``double``. ``/`` is always a double division. An int stored into an array is converted
  to a double in both languages.

Anything else is refused with :class:`ValueError` naming the construct.
"""
from __future__ import annotations

import ast
import math

_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_AUGMENTED = {ast.Add: "+=", ast.Sub: "-=", ast.Mult: "*="}


def _refuse(node) -> ValueError:
    return ValueError(f"ctranslate: no C for {ast.unparse(node)!r}")


class _Function:
    """One function of the subset, its locals typed."""

    def __init__(self, fn: ast.FunctionDef):
        if fn.args.vararg or fn.args.kwarg or fn.args.kwonlyargs or fn.args.defaults \
                or fn.decorator_list:
            raise _refuse(fn.args)
        self.fn = fn
        self.arrays = [a.arg for a in fn.args.args]
        self.ints: set[str] = set()
        self.doubles: set[str] = set()
        self._type_locals()

    # -- types ----------------------------------------------------------------------------
    def _assignments(self):
        """``(name, value or None)`` for every local assignment (None: a loop variable)."""
        for node in ast.walk(self.fn):
            if isinstance(node, ast.Assign):
                if len(node.targets) != 1:
                    raise _refuse(node)
                if isinstance(node.targets[0], ast.Name):
                    yield node.targets[0].id, node.value
            elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
                yield node.target.id, ast.BinOp(ast.Name(node.target.id), node.op, node.value)
            elif isinstance(node, ast.For) and isinstance(node.target, ast.Name):
                yield node.target.id, None

    def _type_locals(self) -> None:
        assigned = list(self._assignments())
        names = {name for name, _ in assigned}
        clash = names & set(self.arrays)
        if clash:
            raise ValueError(f"ctranslate: the array argument(s) {sorted(clash)} are assigned to")
        # start from "every local is an int" and demote until nothing changes
        ints = set(names)
        changed = True
        while changed:
            changed = False
            for name, value in assigned:
                if name in ints and value is not None and not self._is_int(value, ints):
                    ints.discard(name)
                    changed = True
        self.ints, self.doubles = ints, names - ints

    def _is_int(self, e, ints) -> bool:
        if isinstance(e, ast.Constant):
            return type(e.value) is int
        if isinstance(e, ast.Name):
            return e.id in ints
        if isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id == "int":
            return True
        if isinstance(e, ast.BinOp) and type(e.op) in (ast.Add, ast.Sub, ast.Mult):
            return self._is_int(e.left, ints) and self._is_int(e.right, ints)
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
            return self._is_int(e.operand, ints)
        return False

    # -- expressions ----------------------------------------------------------------------
    def expr(self, e) -> str:
        if isinstance(e, ast.BinOp) and type(e.op) in _BINARY:
            return f"({self.expr(e.left)} {_BINARY[type(e.op)]} {self.expr(e.right)})"
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
            return f"(-{self.expr(e.operand)})"
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.Not):
            return f"(!{self.expr(e.operand)})"
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(self.expr(v) for v in e.values) + ")"
        if isinstance(e, ast.Compare) and len(e.ops) == 1 and type(e.ops[0]) in _COMPARE:
            return f"({self.expr(e.left)} {_COMPARE[type(e.ops[0])]} {self.expr(e.comparators[0])})"
        if isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and len(e.args) == 1 \
                and not e.keywords and e.func.id in ("int", "abs"):
            if e.func.id == "int":
                return f"((int) {self.expr(e.args[0])})"
            inner = self.expr(e.args[0])
            return f"abs({inner})" if self._is_int(e.args[0], self.ints) else f"fabs({inner})"
        if isinstance(e, ast.Name):
            if e.id not in self.ints and e.id not in self.doubles:
                raise ValueError(f"ctranslate: {e.id!r} is used but never assigned")
            return e.id
        if isinstance(e, ast.Constant) and type(e.value) is float and math.isfinite(e.value):
            return repr(e.value)  # the shortest repr reads back as the same double
        if isinstance(e, ast.Constant) and type(e.value) is int:
            return str(e.value)
        if isinstance(e, ast.Subscript) and isinstance(e.value, ast.Name) \
                and e.value.id in self.arrays and not isinstance(e.slice, ast.Slice):
            if not self._is_int(e.slice, self.ints):
                raise ValueError(f"ctranslate: the index of {ast.unparse(e)!r} is not an int")
            return f"{e.value.id}[{self.expr(e.slice)}]"
        raise _refuse(e)

    # -- statements -----------------------------------------------------------------------
    def block(self, body, ind: str) -> list[str]:
        out = []
        for st in body:
            if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant) \
                    and isinstance(st.value.value, str):
                continue  # a docstring
            if isinstance(st, ast.Pass):
                continue
            if isinstance(st, ast.Assign):
                target = st.targets[0]
                if isinstance(target, ast.Name):
                    out.append(f"{ind}{target.id} = {self.expr(st.value)};")
                elif isinstance(target, ast.Subscript):
                    out.append(f"{ind}{self.expr(target)} = {self.expr(st.value)};")
                else:
                    raise _refuse(st)
            elif isinstance(st, ast.AugAssign) and type(st.op) in _AUGMENTED:
                target = st.target.id if isinstance(st.target, ast.Name) else self.expr(st.target)
                out.append(f"{ind}{target} {_AUGMENTED[type(st.op)]} {self.expr(st.value)};")
            elif isinstance(st, ast.If):
                out.append(f"{ind}if ({self.expr(st.test)}) {{")
                out += self.block(st.body, ind + "    ")
                if st.orelse:
                    out.append(f"{ind}}} else {{")
                    out += self.block(st.orelse, ind + "    ")
                out.append(f"{ind}}}")
            elif isinstance(st, ast.For) and isinstance(st.target, ast.Name) \
                    and isinstance(st.iter, ast.Call) and getattr(st.iter.func, "id", "") == "range" \
                    and len(st.iter.args) == 1 and not st.iter.keywords and not st.orelse:
                i = st.target.id
                bound = st.iter.args[0]
                if not self._is_int(bound, self.ints):
                    raise ValueError(f"ctranslate: range({ast.unparse(bound)}) is not of an int")
                out.append(f"{ind}for ({i} = 0; {i} < {self.expr(bound)}; {i}++) {{")
                out += self.block(st.body, ind + "    ")
                out.append(f"{ind}}}")
            elif isinstance(st, ast.Break):
                out.append(f"{ind}break;")
            elif isinstance(st, ast.Return) and st.value is not None:
                if not self._is_int(st.value, self.ints):
                    raise ValueError(f"ctranslate: {ast.unparse(st)!r} does not return an int")
                out.append(f"{ind}return {self.expr(st.value)};")
            else:
                raise _refuse(st)
        return out

    def c(self, name: str, static: bool = True) -> str:
        """The C function ``int name(double *a, ...)``."""
        last = self.fn.body[-1] if self.fn.body else None
        if not isinstance(last, ast.Return):
            raise ValueError(f"ctranslate: {self.fn.name}() must end with a return statement")
        body = self.block(self.fn.body, "    ")
        decl = []
        ints, doubles = sorted(self.ints), sorted(self.doubles)
        decl += [f"    int {', '.join(ints[k:k + 10])};" for k in range(0, len(ints), 10)]
        decl += [f"    double {', '.join(doubles[k:k + 8])};" for k in range(0, len(doubles), 8)]
        args = ", ".join(f"double *{a}" for a in self.arrays)
        head = f"{'static ' if static else ''}int {name}({args})"
        return "\n".join([head, "{", *decl, *body, "}"]) + "\n"


def translate(source: str) -> dict:
    """``{function name: C source}`` of every function in ``source``: static C functions of
    the same names, each ending, as the Python function must, in a ``return``
    (so that both return an int on every path).

    Raises
    ------
    ValueError
        A construct outside the subset (the message names it).
    """
    tree = ast.parse(source)
    out = {}
    for node in tree.body:
        if not isinstance(node, ast.FunctionDef):
            raise _refuse(node)
        fn = _Function(node)
        out[node.name] = fn.c(node.name)
    return out
