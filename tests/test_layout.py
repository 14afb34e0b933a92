"""The ctypes mirrors of `jaxsph.engine_c` against the C library's own layout table.

``librefsph.so`` exports ``offsetof``/``sizeof`` of every field of its public structs
(``refsph_struct_field``, ``refsph_struct_size``) and the counts the binding needs
(status codes, task subtypes, the lengths of ``busy`` and ``ntasks_by_type``). A
mirror whose field names, order, offsets, sizes or total size differ from the C
structs fails here, instead of reading the wrong bytes at run time.
"""

import ctypes

import pytest

from jaxsph import engine_c, refsph_lib


@pytest.fixture(scope="module")
def lib():
    """The C library (skipped where none is built)."""
    try:
        return refsph_lib.load()
    except FileNotFoundError as exc:
        pytest.skip(str(exc))


def _mirror_layout(cls) -> list[tuple[str, int, int]]:
    return [(name, getattr(cls, name).offset, getattr(cls, name).size)
            for name, _ in cls._fields_]


@pytest.mark.parametrize("struct", ["refsph_params", "refsph_task_record",
                                    "refsph_step_stats"])
def test_mirror_matches_c_layout(lib, struct):
    size, fields = engine_c.struct_layout(struct)
    assert size > 0 and fields, f"the library has no layout of struct {struct}"
    cls = engine_c.MIRRORS[struct]
    assert _mirror_layout(cls) == fields, f"ctypes mirror of struct {struct} differs from C"
    assert ctypes.sizeof(cls) == size, f"sizeof(struct {struct}) is {size} in C"


def test_every_public_struct_has_a_mirror(lib):
    assert set(engine_c.MIRRORS) == {"refsph_params", "refsph_task_record",
                                     "refsph_step_stats"}
    assert engine_c.struct_layout("no_such_struct") == (0, [])


def test_counts_and_names_come_from_c(lib):
    assert len(engine_c.STATUS) == lib.refsph_status_count()
    assert engine_c.STATUS[engine_c.OK] == "OK"
    assert {"EINVAL", "ENOMEM"} <= set(engine_c.STATUS.values())
    assert tuple(engine_c.SUBTYPES) == tuple(lib.refsph_task_subtype_name(k).decode()
                                      for k in range(lib.refsph_task_subtype_count()))
    stats = engine_c.MIRRORS["refsph_step_stats"]
    assert stats.busy.size // ctypes.sizeof(ctypes.c_double) == lib.refsph_max_threads()
    assert stats.ntasks_by_type.size // ctypes.sizeof(ctypes.c_int) == \
        lib.refsph_max_task_types()
    assert len(engine_c.task_type_names()) <= lib.refsph_max_task_types()
