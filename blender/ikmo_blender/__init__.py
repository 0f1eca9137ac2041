"""ikmo motions in Blender: import a generated ``.npz`` as a keyed armature with its trajectory and
keyframes, and render it in the paper's figure style with one click.

Build the installable zip from the ikmo checkout (it adds the rig fitter and skeleton tables):
``python -m ikmo.export.blender_addon build -o dist/ikmo_blender.zip``.
"""

from __future__ import annotations

bl_info = {
    "name": "ikmo motion",
    "author": "ikmo contributors",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "File > Import > ikmo motion (.npz); 3D View > Sidebar > ikmo",
    "description": "Import ikmo generated motions (armature, trajectory, keyframes) and render them like the paper",
    "category": "Import-Export",
}

import bpy  # noqa: E402
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty  # noqa: E402
from bpy_extras.io_utils import ImportHelper  # noqa: E402

_LENGTHS = (
    ("mean", "Mean bone lengths", "Each bone's mean length over the motion (smallest average error)"),
    ("first", "First frame", "Bone lengths of the first frame"),
)


class IMPORT_ANIM_OT_ikmo_npz(bpy.types.Operator, ImportHelper):
    """Import an ikmo motion (.npz): armature keyed on every frame, trajectory curves, keyframe markers"""

    bl_idname = "import_anim.ikmo_npz"
    bl_label = "Import ikmo motion"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 - Blender reads a plain set

    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"})
    lengths: EnumProperty(name="Bone lengths", items=_LENGTHS, default="mean")
    trajectory: BoolProperty(name="Trajectory curves", default=True, description="Add the target trajectory and the root path")
    markers: BoolProperty(name="Keyframe markers", default=True, description="Mark keyframe poses on the timeline")
    set_scene: BoolProperty(name="Set scene frames and fps", default=True)

    def execute(self, context):
        from .importer import MotionFileError, import_motion

        try:
            arm = import_motion(context, self.filepath, lengths=self.lengths, trajectory=self.trajectory,
                                markers=self.markers, set_scene=self.set_scene)
        except MotionFileError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        err_cm = 100 * float(arm["ikmo_fit_max_error_m"])
        self.report({"INFO"}, f"Imported {arm['ikmo_frames']} frames as {arm.name} (fit max error {err_cm:.2f} cm)")
        return {"FINISHED"}


class IKMO_OT_render_paper(bpy.types.Operator):
    """Set up camera, light, ground and onion-skin ghosts for the active ikmo armature and render to PNG"""

    bl_idname = "ikmo.render_paper"
    bl_label = "Render like the paper"
    bl_options = {"REGISTER"}  # noqa: RUF012 - Blender reads a plain set

    filepath: StringProperty(name="Output", subtype="FILE_PATH", default="//ikmo_paper.png")
    ghosts: IntProperty(name="Ghost frames", default=16, min=1, max=200)
    resolution_x: IntProperty(name="Width", default=1280, min=16, max=8192)
    resolution_y: IntProperty(name="Height", default=720, min=16, max=8192)
    samples: IntProperty(name="Samples", default=32, min=1, max=4096)
    engine: EnumProperty(
        name="Engine",
        items=(("CYCLES", "Cycles", "Works headless and on CPU"), ("BLENDER_EEVEE_NEXT", "EEVEE", "Fast; needs a GPU context")),
        default="CYCLES",
    )
    render: BoolProperty(name="Render", default=True, description="Off: only build the scene")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "ARMATURE" and "ikmo_skeleton" in obj

    def execute(self, context):
        from .paper_render import build_scene, render_png

        try:
            build_scene(context, context.active_object, ghosts=self.ghosts, resolution=(self.resolution_x, self.resolution_y),
                        samples=self.samples, engine=self.engine)
        except ValueError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        if self.render:
            path = render_png(context.scene, self.filepath)
            self.report({"INFO"}, f"Rendered {path}")
        return {"FINISHED"}


class IKMO_PT_sidebar(bpy.types.Panel):
    bl_label = "ikmo"
    bl_idname = "IKMO_PT_sidebar"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ikmo"

    def draw(self, context):
        col = self.layout.column()
        col.operator(IMPORT_ANIM_OT_ikmo_npz.bl_idname, text="Import motion (.npz)", icon="IMPORT")
        col.operator(IKMO_OT_render_paper.bl_idname, icon="RENDER_STILL")
        obj = context.active_object
        if obj is not None and "ikmo_text" in obj:
            col.label(text=str(obj["ikmo_text"])[:60])
            col.label(text=f"{obj['ikmo_frames']} frames, keyframes {list(obj['ikmo_keyframes'])}")


def _menu_import(self, context):
    self.layout.operator(IMPORT_ANIM_OT_ikmo_npz.bl_idname, text="ikmo motion (.npz)")


_CLASSES = (IMPORT_ANIM_OT_ikmo_npz, IKMO_OT_render_paper, IKMO_PT_sidebar)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(_menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(_menu_import)
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
