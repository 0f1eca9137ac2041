"""ikmo motions in Blender: generate one from a prompt, a curve and keyed poses (through
``ikmo serve`` or the ``ikmo`` command), import a generated ``.npz`` as a keyed armature with its
trajectory and keyframes, and render it in the paper's figure style with one click.

Build the installable zip from the ikmo checkout (it adds the rig fitter and skeleton tables):
``python -m ikmo.export.blender_addon build -o dist/ikmo_blender.zip``.
"""

from __future__ import annotations

bl_info = {
    "name": "ikmo motion",
    "author": "ikmo contributors",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "3D View > Sidebar > ikmo (Generate, Import, Render); File > Import > ikmo motion (.npz)",
    "description": "Generate motion from text, a curve and keyed poses with ikmo; import ikmo motions and render them like the paper",
    "category": "Import-Export",
}

import bpy  # noqa: E402
from bpy.props import (  # noqa: E402
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)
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


def _is_curve(self, obj):
    return obj.type == "CURVE"


def _is_armature(self, obj):
    return obj.type == "ARMATURE"


class IkmoImageKeyframe(bpy.types.PropertyGroup):
    frame: IntProperty(name="Frame", default=1, description="Scene frame of the pose in the image")
    filepath: StringProperty(name="Image", subtype="FILE_PATH", description="A photo of a person in the pose")


class IkmoGenerateSettings(bpy.types.PropertyGroup):
    prompt: StringProperty(name="Prompt", default="a person walks", description="What the person does, in words")
    path: PointerProperty(name="Path", type=bpy.types.Object, poll=_is_curve,
                          description="A curve (Bezier or poly): the pelvis's ground path; its height is ignored")
    armature: PointerProperty(name="Poses from", type=bpy.types.Object, poll=_is_armature,
                              description="An ikmo, Mixamo or SMPL-named armature: its poses at its keyed frames become keyframes")
    images: CollectionProperty(type=IkmoImageKeyframe)
    seed: IntProperty(name="Seed", default=0, min=0)
    steps: IntProperty(name="Steps", default=0, min=0, max=1000, description="Sampler steps (0: ikmo's default)")
    server: StringProperty(name="Server", default="http://127.0.0.1:8765", description="A running `ikmo serve`")
    command: StringProperty(name="ikmo command", default="ikmo", description="Used when no server answers")
    progress: bpy.props.FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    status: StringProperty(name="Status", default="")
    running: BoolProperty(default=False)


_JOBS: dict[str, object] = {}  # scene name -> the GenerateJob in flight (Blender data cannot hold Python objects)


def finish_generation(context, job, settings) -> bpy.types.Object:
    """Import a finished job's motion at the scene's frame rate, from the scene's first frame."""
    from .importer import import_motion

    scene = context.scene
    fps = scene.render.fps / scene.render.fps_base
    name = "_".join(settings.prompt.split()[:4]).lower()[:40] or "motion"  # the armature becomes ikmo_<name>
    arm = import_motion(context, str(job.result), fps=fps, frame_start=scene.frame_start, set_scene=False, name=name)
    back = job.request.placement.blender_matrix()  # from the model's frame to where the path lies
    for obj in arm.users_collection[0].objects:
        obj.matrix_world = back @ obj.matrix_world
    arm["ikmo_generated_via"] = job.via
    return arm


class IKMO_OT_generate(bpy.types.Operator):
    """Generate a motion from the prompt, the path curve and the keyed poses, then import it"""

    bl_idname = "ikmo.generate"
    bl_label = "Generate"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 - Blender reads a plain set

    wait: BoolProperty(default=False, options={"HIDDEN", "SKIP_SAVE"}, description="Block until done (scripts, tests)")

    def execute(self, context):
        from .generate import GenerateError, GenerateJob, build_request

        settings = context.scene.ikmo_generate
        if settings.running:
            self.report({"WARNING"}, "ikmo: a generation is already running")
            return {"CANCELLED"}
        try:
            request = build_request(context, settings)
        except GenerateError as e:
            settings.status = f"failed: {e}"
            self.report({"ERROR"}, f"ikmo: {e}")
            return {"CANCELLED"}
        job = GenerateJob(request, settings.server, settings.command).start()
        settings.running, settings.progress, settings.status = True, 0.0, "starting"
        if self.wait:
            job.wait()
            return self._finish(context, job)
        _JOBS[context.scene.name] = job
        self._timer = context.window_manager.event_timer_add(0.25, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        job = _JOBS.get(context.scene.name)
        settings = context.scene.ikmo_generate
        if job is None:
            settings.running = False
            return {"CANCELLED"}
        settings.progress, settings.status = job.progress, job.state
        for area in context.screen.areas if context.screen else ():
            area.tag_redraw()
        if not job.finished:
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        del _JOBS[context.scene.name]
        return self._finish(context, job)

    def _finish(self, context, job):
        from .importer import MotionFileError

        settings = context.scene.ikmo_generate
        settings.running = False
        settings.progress, settings.status = job.progress, job.state
        if job.state != "done":
            settings.status = f"failed: {job.message}"
            self.report({"ERROR"}, f"ikmo: {job.message}")
            return {"CANCELLED"}
        try:
            arm = finish_generation(context, job, settings)
        except (MotionFileError, ValueError) as e:
            self.report({"ERROR"}, f"ikmo: {e}")
            return {"CANCELLED"}
        settings.status = f"imported {arm.name} (via {job.via})"
        self.report({"INFO"}, f"ikmo: {settings.status}")
        return {"FINISHED"}


class IKMO_OT_image_add(bpy.types.Operator):
    """Add an image keyframe at the current frame"""

    bl_idname = "ikmo.image_keyframe_add"
    bl_label = "Add image keyframe"

    def execute(self, context):
        item = context.scene.ikmo_generate.images.add()
        item.frame = context.scene.frame_current
        return {"FINISHED"}


class IKMO_OT_image_remove(bpy.types.Operator):
    """Remove an image keyframe"""

    bl_idname = "ikmo.image_keyframe_remove"
    bl_label = "Remove image keyframe"

    index: IntProperty(default=0)

    def execute(self, context):
        context.scene.ikmo_generate.images.remove(self.index)
        return {"FINISHED"}


class _SidebarPanel:
    """Where ikmo's panels live: the 3D View's sidebar, tab "ikmo"."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ikmo"


class IKMO_PT_generate(_SidebarPanel, bpy.types.Panel):
    bl_label = "ikmo: Generate"
    bl_idname = "IKMO_PT_generate"

    def draw(self, context):
        settings = context.scene.ikmo_generate
        col = self.layout.column()
        col.prop(settings, "prompt", text="")
        col.prop(settings, "path")
        col.prop(settings, "armature")
        for i, item in enumerate(settings.images):
            row = col.row(align=True)
            row.prop(item, "frame", text="")
            row.prop(item, "filepath", text="")
            row.operator(IKMO_OT_image_remove.bl_idname, text="", icon="X").index = i
        col.operator(IKMO_OT_image_add.bl_idname, icon="IMAGE_DATA")
        row = col.row(align=True)
        row.prop(settings, "seed")
        row.prop(settings, "steps")
        col.prop(settings, "server")
        col.prop(settings, "command")
        if settings.running:
            col.progress(factor=settings.progress, type="BAR", text=f"{settings.status} {100 * settings.progress:.0f} %")
        else:
            col.operator(IKMO_OT_generate.bl_idname, icon="PLAY")
            if settings.status:
                col.label(text=settings.status[:80])


class IKMO_PT_sidebar(_SidebarPanel, bpy.types.Panel):
    bl_label = "ikmo"
    bl_idname = "IKMO_PT_sidebar"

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


_CLASSES = (
    IkmoImageKeyframe, IkmoGenerateSettings, IMPORT_ANIM_OT_ikmo_npz, IKMO_OT_render_paper, IKMO_OT_generate,
    IKMO_OT_image_add, IKMO_OT_image_remove, IKMO_PT_generate, IKMO_PT_sidebar,
)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.ikmo_generate = PointerProperty(type=IkmoGenerateSettings)
    bpy.types.TOPBAR_MT_file_import.append(_menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(_menu_import)
    del bpy.types.Scene.ikmo_generate
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
