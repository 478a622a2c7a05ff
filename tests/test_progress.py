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
    # the job writes the solve; Blender's packer runs after it in the operator's finish
    # step, so the reference is the operator with the add-on's own packer
    assert bpy.ops.uv.constrained_unwrap(packer='SHELF') == {'FINISHED'}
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


class _FakeOperator:
    """What ``modal`` uses of the operator instance (Blender creates real ones only for a
    window): the job, the progress and the report, with the operator's own helpers."""

    def __init__(self, job, context):
        self._job, self._t0, self.reports = job, 0.0, []
        # the operator's properties `_finish` reads: the add-on's packer (Blender's packer
        # after the write is the texel tests' subject)
        self.placement, self.packer = "PACK", "SHELF"
        self._progress = op_unwrap.Progress(context)
        cls = op_unwrap.UV_OT_constrained_unwrap
        self._cancelled = cls._cancelled.__get__(self)
        self._finish = cls._finish.__get__(self)

    def _end_modal(self, context):
        self._progress.end()

    def report(self, kind, text):
        self.reports.append((set(kind), text))


def _event(kind):
    from types import SimpleNamespace
    return SimpleNamespace(type=kind, value='PRESS')


def test_modal_esc_and_timer_steps(scene):
    """``modal`` itself: TIMER runs one step, navigation passes through, Esc cancels with
    nothing written, a listener returning True cancels, and the last TIMER writes."""
    from constrained_unwrap.unwrap import UnwrapSettings
    modal = op_unwrap.UV_OT_constrained_unwrap.modal
    ob = two_sheets()
    edit(ob)
    before = stored_uv(ob).tobytes()
    fake = _FakeOperator(op_unwrap.ModalUnwrap(bpy.context, UnwrapSettings()), bpy.context)
    assert modal(fake, bpy.context, _event('TIMER')) == {'RUNNING_MODAL'}
    assert modal(fake, bpy.context, _event('WHEELUPMOUSE')) == {'PASS_THROUGH'}
    assert modal(fake, bpy.context, _event('A')) == {'RUNNING_MODAL'}
    assert modal(fake, bpy.context, _event('ESC')) == {'CANCELLED'}
    assert fake.reports[-1] == ({'WARNING'}, "cancelled: UVs left unchanged")
    assert stored_uv(ob).tobytes() == before

    op_unwrap.progress_listeners.append(lambda f, text: "placing" in text)
    fake = _FakeOperator(op_unwrap.ModalUnwrap(bpy.context, UnwrapSettings()), bpy.context)
    results = [modal(fake, bpy.context, _event('TIMER')) for _ in range(2)]
    assert results == [{'RUNNING_MODAL'}, {'CANCELLED'}]
    assert "cancelled before sheets: placing islands" in fake.reports[-1][1]
    assert stored_uv(ob).tobytes() == before
    op_unwrap.progress_listeners.clear()

    fake = _FakeOperator(op_unwrap.ModalUnwrap(bpy.context, UnwrapSettings()), bpy.context)
    results = [modal(fake, bpy.context, _event('TIMER')) for _ in range(4)]
    assert results == [{'RUNNING_MODAL'}] * 3 + [{'FINISHED'}]
    assert bpy.context.mode == 'EDIT_MESH'
    assert report().startswith("ok: 2 islands")
    assert stored_uv(ob).tobytes() != before
