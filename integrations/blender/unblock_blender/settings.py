"""Owns: the add-on's settings, as Blender properties. `scene.unblock` (`SceneSettings`) holds the
shot: watch folder, shot name, default tolerances, method, the keys with their per-key and
per-bone overrides, the binary, the auto-send / auto-load switches, and what the last send
recorded for loading the result. The add-on preferences hold the default `unblock` binary.
"""

import os
import shutil

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from . import actions, shot

# Custom property on a loaded result action: the name of the blocking action it details.
BLOCKING_OF_RESULT = "unblock_blocking"


def tolerance_property(name, default, description):
    return FloatProperty(name=name, default=default, min=0.0, max=1.0, precision=2, step=5, description=description)


class JointTolerance(bpy.types.PropertyGroup):
    """One bone's tolerance in one key (`[key.joints]`); `name` is the bone's name."""

    tolerance: tolerance_property("Tolerance", shot.DEFAULT_TOLERANCE_POSED, "How much of this bone's authored pose survives in this key")


class KeyTolerance(bpy.types.PropertyGroup):
    """A key (a keyframed frame of the action) and its overrides (`[[key]]`)."""

    frame: IntProperty(name="Frame", description="Scene frame holding the key")
    use_tolerance: BoolProperty(name="Override", description="Give this key its own tolerance for its posed joints")
    tolerance: tolerance_property("Tolerance", shot.DEFAULT_TOLERANCE_POSED, "This key's tolerance for its posed joints")
    joints: CollectionProperty(type=JointTolerance)


def _active_armature():
    obj = bpy.context.view_layer.objects.active if bpy.context.view_layer else None
    return obj if obj is not None and obj.type == "ARMATURE" else None


def blocking_action(obj):
    """The blocking action of armature `obj`: the one it plays, or the one its loaded result
    details; None without either."""
    action = actions.playing(obj)
    if action is not None and BLOCKING_OF_RESULT in action:
        return bpy.data.actions.get(action[BLOCKING_OF_RESULT])
    return action


def _get_shot(self):
    if self.shot_name:
        return self.shot_name
    obj = _active_armature()
    action = blocking_action(obj) if obj is not None else None
    return shot.safe_name(action.name) if action is not None else ""


def _set_shot(self, value):
    self.shot_name = shot.safe_name(value) if value.strip() else ""


def _auto_load_changed(self, context):
    from . import handlers  # here, not at the top: handlers imports this module (through loop)

    handlers.auto_load_changed(self.id_data)


class SceneSettings(bpy.types.PropertyGroup):
    watch_dir: StringProperty(
        name="Watch folder", subtype="DIR_PATH", description="Folder the shot is sent to (the folder `unblock watch` watches)"
    )
    shot: StringProperty(
        name="Shot",
        get=_get_shot,
        set=_set_shot,
        description="File name of the shot in the watch folder (default: the blocking action's name, made safe for a file name)",
    )
    shot_name: StringProperty(options={"HIDDEN"})
    tolerance_posed: tolerance_property("Posed", shot.DEFAULT_TOLERANCE_POSED, "Default tolerance of the joints a key poses")
    tolerance_unposed: tolerance_property("Unposed", shot.DEFAULT_TOLERANCE_UNPOSED, "Default tolerance of the joints a key leaves unposed")
    method: EnumProperty(name="Method", items=[(m, m, f"unblock detail --method {m}") for m in shot.METHODS], default=shot.METHODS[0])
    keys: CollectionProperty(type=KeyTolerance)
    active_key: IntProperty(name="Key", default=0)
    bone_tolerance: tolerance_property("Bone tolerance", 0.95, "Tolerance the selected bones get in the active key")
    binary: StringProperty(
        name="unblock binary", subtype="FILE_PATH", description="Path of the `unblock` binary (empty: the add-on preference)"
    )
    auto_send: BoolProperty(name="Send on save", description="Send the shot every time the .blend file is saved")
    auto_load: BoolProperty(
        name="Auto-load result", description="Load the result whenever it changes on disk (checked every 0.5 s)", update=_auto_load_changed
    )
    # Recorded by a successful send, for loading its result.
    armature: PointerProperty(type=bpy.types.Object, options={"HIDDEN"})
    sent_frame_start: IntProperty(options={"HIDDEN"})


class Preferences(bpy.types.AddonPreferences):
    # The add-on's module: "unblock_blender" installed as a legacy add-on, "bl_ext.REPO.unblock_blender" as an extension.
    bl_idname = __package__

    binary: StringProperty(name="unblock binary", subtype="FILE_PATH", default="unblock", description="Path of the `unblock` binary, or a name on PATH")

    def draw(self, context):
        self.layout.prop(self, "binary")


def binary(context, scene):
    """The `unblock` binary to run: the scene's, else the preference's, else `unblock`, found on
    PATH when it is a bare name; raises ShotError when it cannot be found."""
    prefs = context.preferences.addons.get(__package__)
    chosen = scene.unblock.binary or (prefs.preferences.binary if prefs else "") or "unblock"
    path = bpy.path.abspath(chosen)
    found = shutil.which(path) if os.sep not in path else (path if os.access(path, os.X_OK) and os.path.isfile(path) else None)
    if found is None:
        raise shot.ShotError(f"unblock binary '{chosen}' not found (set it in the panel or in the add-on's preferences)")
    return found


CLASSES = (JointTolerance, KeyTolerance, SceneSettings, Preferences)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.unblock = PointerProperty(type=SceneSettings)


def unregister():
    del bpy.types.Scene.unblock
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
