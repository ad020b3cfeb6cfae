"""Owns: drawing. One panel, "unblock", in the sidebar of the 3D view and of the Dope Sheet: the
shot's settings, the key list with its overrides, the loop's buttons, the last message, and the
result's report or error. Drawing only reads: every change goes through an operator.
"""

import textwrap

import bpy

from . import actions, loop, settings, shot, status
from .shot import ShotError

# Characters a line of a message holds in the sidebar at its default width.
WRAP_CHARS = 22


def _wrapped(layout, text, icon="NONE"):
    column = layout.column(align=True)
    for i, line in enumerate(textwrap.wrap(text, WRAP_CHARS) or [""]):
        column.label(text=line, icon=icon if i == 0 else "BLANK1")


class UNBLOCK_UL_keys(bpy.types.UIList):
    """The keys: scene frame (a bone icon when some bones have their own tolerance), and this
    key's own tolerance when it is overridden."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.label(text=str(item.frame), icon="BONE_DATA" if len(item.joints) else "KEYFRAME")
        row.prop(item, "use_tolerance", text="")
        value = row.row(align=True)
        value.active = item.use_tolerance
        value.prop(item, "tolerance", text="")


def _draw_shot(layout, s, obj):
    column = layout.column(align=True)
    column.label(text="Watch folder")
    column.prop(s, "watch_dir", text="")
    column.separator()
    column.prop(s, "shot")
    if obj is None or obj.type != "ARMATURE":
        column.label(text="Select an armature", icon="ERROR")
        return
    action = actions.playing(obj)
    column.label(text=f"{obj.name}: {action.name if action else 'no action'}", icon="ARMATURE_DATA")


def _draw_keys(layout, s, obj):
    box = layout.box()
    header = box.row()
    header.label(text="Tolerances")
    header.operator("unblock.refresh_keys", text="", icon="FILE_REFRESH")
    column = box.column(align=True)
    column.prop(s, "tolerance_posed")
    column.prop(s, "tolerance_unposed")
    box.prop(s, "method", text="")
    box.template_list("UNBLOCK_UL_keys", "", s, "keys", s, "active_key", rows=4)
    if obj is not None and obj.type == "ARMATURE" and settings.BLOCKING_OF_RESULT not in (actions.playing(obj) or {}):
        if actions.key_frames(obj) != [k.frame for k in s.keys]:
            _wrapped(box, "The action's keys changed: refresh the list", icon="INFO")
    if not 0 <= s.active_key < len(s.keys):
        return
    key = s.keys[s.active_key]
    bones = box.column(align=True)
    bones.label(text=f"Bones at frame {key.frame}" if len(key.joints) else f"No bone overrides at frame {key.frame}")
    for joint in key.joints:
        bones.prop(joint, "tolerance", text=joint.name)
    box.label(text="Selected bones")
    row = box.row(align=True)
    row.prop(s, "bone_tolerance", text="")
    row.operator("unblock.set_bone_tolerance", text="Set")
    row.operator("unblock.clear_bone_tolerance", text="", icon="X")


def _draw_result(layout, scene, s):
    try:
        paths = loop.paths_for(scene, write=False)
    except ShotError:
        return
    error = shot.current_error(paths)
    if error is not None:
        box = layout.box()
        box.label(text=f"{paths.shot} failed", icon="ERROR")
        if error["file"]:
            _wrapped(box, f"File: {error['file']}")
        if error["line"]:
            box.label(text=f"Line: {error['line']}")
        _wrapped(box, error["message"])
        return
    report = status.report(paths)
    if not report:
        return
    box = layout.box()
    box.label(text=f"Report: {report.get('method_label', '')}, {report.get('output_frames', '?')} frames")
    grid = box.grid_flow(row_major=True, columns=4, even_columns=True, align=True)
    for title in ("Key", "To", "Shift", "Error"):
        grid.label(text=title)
    scene_fps = scene.render.fps / scene.render.fps_base
    per_output_frame = scene_fps / (report.get("output_fps") or scene_fps)
    for key in report.get("keys", []):
        grid.label(text=str(s.sent_frame_start + key["authored_frame"]))
        grid.label(text=f"{s.sent_frame_start + key['detailed_frame'] * per_output_frame:g}")
        grid.label(text=f"{key['shift_frames']:+d}")
        grid.label(text=f"{100 * key['key_error_m']:.0f} cm")
    for warning in report.get("warnings", []):
        _wrapped(box, warning, icon="ERROR")


def draw_panel(layout, context):
    scene = context.scene
    s = scene.unblock
    obj = context.active_object
    _draw_shot(layout, s, obj)
    _draw_keys(layout, s, obj)

    column = layout.column(align=True)
    column.operator("unblock.send", icon="EXPORT")
    column.operator("unblock.detail_now", icon="PLAY", text="Detailing..." if loop.running(scene) else "Detail now")
    column.operator("unblock.load_result", icon="IMPORT")
    column = layout.column(align=True)
    column.prop(s, "auto_send")
    column.prop(s, "auto_load")
    row = layout.row(align=True)
    row.label(text="Show")
    row.operator("unblock.show_action", text="Blocking").which = "BLOCKING"
    row.operator("unblock.show_action", text="Result").which = "RESULT"
    column = layout.column(align=True)
    column.label(text="Binary (empty: preferences)")
    column.prop(s, "binary", text="")

    shown = status.of(scene)
    if shown.message:
        _wrapped(layout.box(), shown.message, icon="ERROR" if shown.is_error else "INFO")
    _draw_result(layout, scene, s)


class UnblockPanel:
    bl_label = "unblock"
    bl_region_type = "UI"
    bl_category = "unblock"

    def draw(self, context):
        draw_panel(self.layout, context)


class UNBLOCK_PT_view3d(UnblockPanel, bpy.types.Panel):
    bl_space_type = "VIEW_3D"


class UNBLOCK_PT_dopesheet(UnblockPanel, bpy.types.Panel):
    bl_space_type = "DOPESHEET_EDITOR"


CLASSES = (UNBLOCK_UL_keys, UNBLOCK_PT_view3d, UNBLOCK_PT_dopesheet)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
