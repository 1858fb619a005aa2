"""Every public function of the core packages is annotated: all parameters and the return (issue 12).

Public: a module-level function or a method (``__init__`` included; its return is not required)
of a class, defined in a module of ``PACKAGES`` whose name has no part starting with ``_``.
The annotations are not evaluated (the modules use ``from __future__ import annotations``;
typing-only names are imported under ``TYPE_CHECKING``): this checks that they are written.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

PACKAGES = ("ygraph", "sim", "grammar", "patterns", "graph", "single")



def public_functions(package: str):
    """(module name, qualified name, function) of every public function of ``package``."""
    base = importlib.import_module(f"agv_graph_control.{package}")
    modules = [base] + [importlib.import_module(m.name)
                        for m in pkgutil.walk_packages(base.__path__, base.__name__ + ".")]
    for mod in modules:
        if any(part.startswith("_") for part in mod.__name__.split(".")[1:]):
            continue
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj):
                yield mod.__name__, name, obj
            elif inspect.isclass(obj):
                for attr, member in vars(obj).items():
                    if attr.startswith("_") and attr != "__init__":
                        continue
                    f = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
                    if inspect.isfunction(f) and f.__module__ == mod.__name__:
                        yield mod.__name__, f"{name}.{attr}", f


def missing_annotations(name: str, f) -> list[str]:
    """The parameters (and ``return``) of ``f`` without an annotation (``self``/``cls`` need none)."""
    sig = inspect.signature(f)
    out = [p.name for i, p in enumerate(sig.parameters.values())
           if p.annotation is inspect.Parameter.empty and not (i == 0 and p.name in ("self", "cls"))]
    if sig.return_annotation is inspect.Signature.empty and not name.endswith(".__init__"):
        out.append("return")
    return out


def unannotated() -> dict[str, set[str]]:
    found: dict[str, set[str]] = {}
    for package in PACKAGES:
        for module, name, f in public_functions(package):
            if missing_annotations(name, f):
                found.setdefault(module, set()).add(name)
    return found


def test_every_public_core_function_is_annotated():
    found = {m: sorted(names) for m, names in unannotated().items()}
    assert not found, ("public functions without full type hints (annotate every parameter and the "
                       f"return; numpy arrays as numpy.typing.ArrayLike in, np.ndarray out): {found}")


def test_the_checker_sees_a_missing_annotation():
    def f(x: int, y) -> int:
        return x

    def g(self, x: int):
        return x

    def h(x: int) -> int:
        return x

    assert missing_annotations("f", f) == ["y"]
    assert missing_annotations("C.g", g) == ["return"]
    assert missing_annotations("C.__init__", g) == []
    assert missing_annotations("h", h) == []
    assert len(list(public_functions("sim"))) >= 8
