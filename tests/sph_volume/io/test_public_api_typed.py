"""The public API is typed (issue 29, item 5): every parameter (but self/cls) and every
return of the functions in ``sph_volume.io.__all__``, of ``sph_volume.settings``'s public
functions and methods, and of ``operators/api.py`` carries an annotation; dataclass
fields are not typed ``object``/``Any``; the annotations resolve to real objects (under
this interpreter's NumPy, 1.26 or 2), and ``reader_entry`` keeps a reader's signature.

``operators/api.py`` imports bpy, so it is parsed with ``ast``, not imported."""
from __future__ import annotations

import ast
import dataclasses
import inspect
import typing
from pathlib import Path

import numpy.typing as npt
import pytest

from sph_volume import Particles, settings
from sph_volume import io as sio
from sph_volume.io._common import reader_entry

API_FILE = Path(__file__).resolve().parents[3] / "operators" / "api.py"

#: names the modules import only under TYPE_CHECKING, for resolving their annotations
TYPE_CHECKING_NAMES = {"Particles": Particles, "ArrayLike": npt.ArrayLike}


def _members(cls):
    """(qualified name, function) of a class's own public methods and property accessors."""
    out = []
    for name, value in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(value, (staticmethod, classmethod)):
            value = value.__func__
        if isinstance(value, property):
            out += [(f"{cls.__name__}.{name}{suffix}", acc)
                    for suffix, acc in (("", value.fget), (".setter", value.fset),
                                        (".deleter", value.fdel)) if acc is not None]
        elif inspect.isfunction(value):
            out.append((f"{cls.__name__}.{name}", value))
    return out


def _public_objects():
    """(name, function) of the typed API that can be imported, and its dataclasses."""
    funcs, classes = [], []
    for name in sio.__all__:
        obj = getattr(sio, name)
        if inspect.isclass(obj):
            classes.append((f"io.{name}", obj))
            funcs += [(f"io.{q}", f) for q, f in _members(obj)]
        elif callable(obj):
            funcs.append((f"io.{name}", obj))
    for name, obj in vars(settings).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != settings.__name__:
            continue   # private, or imported into settings (TransferFunction)
        if inspect.isclass(obj):
            classes.append((f"settings.{name}", obj))
            funcs += [(f"settings.{q}", f) for q, f in _members(obj)]
        elif inspect.isfunction(obj):
            funcs.append((f"settings.{name}", obj))
    return funcs, classes


FUNCS, CLASSES = _public_objects()


def _missing(sig):
    """Names of the parameters without an annotation (self/cls excepted), and 'return'."""
    params = list(sig.parameters.values())
    if params and params[0].name in ("self", "cls"):
        params = params[1:]
    miss = [p.name for p in params if p.annotation is inspect.Parameter.empty]
    if sig.return_annotation is inspect.Signature.empty:
        miss.append("return")
    return miss


def test_the_api_is_found():
    names = {n for n, _ in FUNCS}
    # not vacuous: the readers, the writers, Format's property, the settings' functions
    assert {"io.read", "io.read_npz", "io.write_gadget", "io.write_phantom_binary",
            "io.matches_extension", "io.Format.filter_glob",
            "settings.auto_transfer", "settings.data_extent",
            "settings.RenderSettings.iso_table"} <= names
    assert {n for n, _ in CLASSES} == {"io.Format", "settings.RenderSettings"}


@pytest.mark.parametrize("name,func", FUNCS, ids=[n for n, _ in FUNCS])
def test_every_parameter_and_return_annotated(name, func):
    # inspect.signature follows __wrapped__: a reader's own signature, not the decorator's
    assert _missing(inspect.signature(func)) == [], f"{name}: unannotated"


@pytest.mark.parametrize("name,func", FUNCS, ids=[n for n, _ in FUNCS])
def test_annotations_resolve(name, func):
    hints = typing.get_type_hints(func, localns=TYPE_CHECKING_NAMES)
    assert "return" in hints


@pytest.mark.parametrize("name,cls", CLASSES, ids=[n for n, _ in CLASSES])
def test_dataclass_fields_typed(name, cls):
    assert dataclasses.is_dataclass(cls)
    hints = typing.get_type_hints(cls, localns=TYPE_CHECKING_NAMES)
    for f in dataclasses.fields(cls):
        assert f.type not in (object, "object", typing.Any, "Any"), f"{name}.{f.name}"
        assert hints[f.name] not in (object, typing.Any), f"{name}.{f.name}"


def test_format_readers_typed():
    """Formats added with io._register are read() entries too."""
    for fmt in sio.FORMATS:
        assert _missing(inspect.signature(fmt.reader)) == [], fmt.name


def _api_functions():
    tree = ast.parse(API_FILE.read_text(encoding="utf-8"), filename=str(API_FILE))
    out = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.append((node.name, node))
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            out += [(f"{node.name}.{n.name}", n) for n in node.body
                    if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    return [(q, n) for q, n in out if not q.rsplit(".", 1)[-1].startswith("_")]


def _ast_missing(node):
    a = node.args
    params = a.posonlyargs + a.args
    if params and params[0].arg in ("self", "cls"):
        params = params[1:]
    params = params + a.kwonlyargs + [p for p in (a.vararg, a.kwarg) if p is not None]
    miss = [p.arg for p in params if p.annotation is None]
    if node.returns is None:
        miss.append("return")
    return miss


def test_operators_api_annotated():
    funcs = _api_functions()
    assert {"import_dataset", "render_dataset", "render_to_exr", "render_animation"} \
        <= {q for q, _ in funcs}
    bad = {q: m for q, n in funcs if (m := _ast_missing(n))}
    assert bad == {}, f"operators/api.py: unannotated {bad}"


def test_reader_entry_keeps_the_signature():
    def reader(path: str, hfact: float = 1.2, *, fields: tuple = ()) -> str:
        """Doc."""
        return path

    wrapped = reader_entry(reader)
    assert wrapped is not reader and wrapped.__wrapped__ is reader
    assert inspect.signature(wrapped) == inspect.signature(reader)
    assert wrapped.__annotations__ == reader.__annotations__
    assert (wrapped.__name__, wrapped.__doc__) == ("reader", "Doc.")
    inspect.signature(wrapped).bind("x", 1.0, fields=("u",))   # what io.read does
    with pytest.raises(TypeError):
        inspect.signature(wrapped).bind("x", nope=1)
    assert wrapped("x") == "x"


@pytest.mark.parametrize("name", ["read_npz", "read_phantom_hdf5", "read_phantom_binary",
                                  "read_pysph", "read_gadget", "read_gadget_hdf5",
                                  "read_bgeo", "read_vtk", "read_vtu", "read_csv",
                                  "read_npy"])
def test_readers_wrapped_with_their_annotations(name):
    func = getattr(sio, name)
    assert func.__wrapped__.__annotations__ == func.__annotations__
    assert func.__annotations__["return"] == "Particles"
