"""Progress and cancel of uv.constrained_unwrap (bpy module, background): the phases the
listeners see, and a cancel between islands leaving every UV map byte for byte as it was."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import constrained_unwrap  # noqa: E402
from constrained_unwrap.operators import unwrap as op_unwrap  # noqa: E402

from meshgen import stored_uv  # noqa: E402
from test_operator import edit, grid, make_object, report  # noqa: E402


@pytest.fixture
def scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    constrained_unwrap.register()
    yield bpy.context.scene
    op_unwrap.progress_listeners.clear()
    if bpy.context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    constrained_unwrap.unregister()


def two_sheets(name="sheets"):
    """One mesh of two disconnected bent grids: two islands."""
    P, polys = grid(4, 3)
    Q = np.asarray(P) + [10.0, 0.0, 0.0]
    n = len(P)
    return make_object(np.vstack([P, Q]), polys + [[v + n for v in f] for f in polys], name)


def test_listener_sees_every_island_and_phase(scene):
    ob = two_sheets()
    edit(ob)
    seen = []
    op_unwrap.progress_listeners.append(lambda f, text: seen.append((f, text)) and False)
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    texts = [t for _, t in seen]
    assert texts == ["sheets: solving island 1 of 2 (24 triangles)",
                     "sheets: solving island 2 of 2 (24 triangles)",
                     "sheets: placing islands", "sheets: checking the result"]
    # 4 steps of one object: fractions 0, 1/4, 2/4, 3/4 (the step about to run)
    assert [f for f, _ in seen] == pytest.approx([0.0, 0.25, 0.5, 0.75], abs=1e-12)


@pytest.mark.parametrize("stop_at", ["island 1 of", "island 2 of", "placing", "checking"])
def test_cancel_from_a_listener_writes_nothing(scene, stop_at):
    a, b = two_sheets("a"), two_sheets("b")
    edit(a, b)
    before = (stored_uv(a).tobytes(), stored_uv(b).tobytes())
    op_unwrap.progress_listeners.append(lambda f, text: text.startswith("b:") and stop_at in text)
    assert bpy.ops.uv.constrained_unwrap() == {'CANCELLED'}
    assert bpy.context.mode == 'EDIT_MESH'
    assert report().startswith("cancelled while ") and "UVs left unchanged" in report()
    bpy.ops.object.mode_set(mode='OBJECT')
    # object a was fully solved before b's cancel: it is not written either
    assert (stored_uv(a).tobytes(), stored_uv(b).tobytes()) == before


def test_listener_that_never_cancels_changes_nothing_in_the_result(scene):
    ob = two_sheets()
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    plain = stored_uv(ob).tobytes()
    edit(ob)
    op_unwrap.progress_listeners.append(lambda f, text: False)
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    assert stored_uv(ob).tobytes() == plain


def test_modal_job_closed_midway_writes_nothing_and_completed_writes_the_same(scene):
    """The Esc path: the job the modal operator steps from its timer."""
    from constrained_unwrap.unwrap import UnwrapSettings
    ob = two_sheets()
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    reference = stored_uv(ob).tobytes()
    me = ob.data
    me.uv_layers.active.uv.foreach_set("vector", np.zeros(2 * len(me.loops), np.float32))
    before = stored_uv(ob).tobytes()
    edit(ob)
    job = op_unwrap.ModalUnwrap(bpy.context, UnwrapSettings())
    assert job.upcoming() == (0.0, "sheets: solving island 1 of 2 (24 triangles)")
    assert job.step() == (0.25, "sheets: solving island 2 of 2 (24 triangles)")
    job.close()                                   # Esc
    bpy.ops.object.mode_set(mode='OBJECT')
    assert stored_uv(ob).tobytes() == before
    edit(ob)
    job = op_unwrap.ModalUnwrap(bpy.context, UnwrapSettings())
    steps = 0
    while job.step() is not None:
        steps += 1
    assert steps == 3 and len(job.solutions) == 1
    assert job.write(None, bpy.context) is not None
    bpy.ops.object.mode_set(mode='OBJECT')
    assert stored_uv(ob).tobytes() == reference
