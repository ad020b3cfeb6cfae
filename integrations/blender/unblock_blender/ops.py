"""Owns: the operators. `unblock.send`, `unblock.load_result` and `unblock.detail_now` are the
interface other tools drive; the rest edit the key list and switch between the blocking and the
result. Each one calls `loop` and shows its outcome in the panel; on bad input it reports the
error (a script calling it gets a RuntimeError) and changes nothing.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty

from . import actions, loop, settings, status
from .shot import RESULT_SUFFIX, ShotError


def _attempt(op, context, work):
    """Runs `work()`; a ShotError becomes the panel's message and the operator's error report."""
    scene = context.scene
    try:
        work()
    except ShotError as e:
        status.say(scene, str(e), is_error=True)
        op.report({"ERROR"}, str(e))
        return {"CANCELLED"}
    op.report({"INFO"}, status.of(scene).message)
    return {"FINISHED"}


class UNBLOCK_OT_send(bpy.types.Operator):
    """Write the active armature's blocking and its sidecar into the watch folder"""

    bl_idname = "unblock.send"
    bl_label = "Send"
    bl_options = {"REGISTER"}

    def execute(self, context):
        return _attempt(self, context, lambda: loop.send(context.scene, context.active_object))


class UNBLOCK_OT_load_result(bpy.types.Operator):
    """Load the detailed result onto the active armature as the action SHOT.detailed"""

    bl_idname = "unblock.load_result"
    bl_label = "Load result"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        return _attempt(self, context, lambda: loop.load_result(context.scene, context.active_object))


class UNBLOCK_OT_detail_now(bpy.types.Operator):
    """Send, detail the shot with the unblock binary (Blender keeps running), then load the result"""

    bl_idname = "unblock.detail_now"
    bl_label = "Detail now"
    bl_options = {"REGISTER"}

    wait: BoolProperty(name="Wait", description="Return only once the result is loaded (for scripts)")

    def execute(self, context):
        scene = context.scene

        def work():
            loop.start_detail(context, scene, context.active_object)
            if self.wait:
                loop.wait(scene)
                shown = status.of(scene)
                if shown.is_error:
                    raise ShotError(shown.message)

        return _attempt(self, context, work)


class UNBLOCK_OT_refresh_keys(bpy.types.Operator):
    """Fill the key list from the active armature's action (overrides of frames still keyed are kept)"""

    bl_idname = "unblock.refresh_keys"
    bl_label = "Refresh keys"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        def work():
            frames = loop.refresh_keys(context.scene, context.active_object)
            status.say(context.scene, f"{len(frames)} keys")

        return _attempt(self, context, work)


def _active_key(context):
    s = context.scene.unblock
    if not 0 <= s.active_key < len(s.keys):
        raise ShotError("No key selected: refresh the key list and pick a key")
    return s.keys[s.active_key]


# Blender 5.0 moved a bone's selection from Bone to PoseBone.
_SELECTION_ON_POSE_BONE = "select" in bpy.types.PoseBone.bl_rna.properties


def _selected_bones(context):
    obj = loop.require_armature(context.active_object)
    bones = obj.pose.bones if _SELECTION_ON_POSE_BONE else obj.data.bones
    names = [b.name for b in bones if b.select]
    if not names:
        raise ShotError(f"No bones of '{obj.name}' are selected")
    return names


class UNBLOCK_OT_set_bone_tolerance(bpy.types.Operator):
    """Give the selected bones the bone tolerance in the active key ([key.joints] in the sidecar)"""

    bl_idname = "unblock.set_bone_tolerance"
    bl_label = "Set for selected bones"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        def work():
            key, names = _active_key(context), _selected_bones(context)
            value = context.scene.unblock.bone_tolerance
            for name in names:
                joint = key.joints.get(name) or key.joints.add()
                joint.name, joint.tolerance = name, value
            status.say(context.scene, f"Key at frame {key.frame}: {len(names)} bone(s) at {value:.2f}")

        return _attempt(self, context, work)


class UNBLOCK_OT_clear_bone_tolerance(bpy.types.Operator):
    """Remove the selected bones' overrides from the active key"""

    bl_idname = "unblock.clear_bone_tolerance"
    bl_label = "Clear for selected bones"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        def work():
            key, names = _active_key(context), _selected_bones(context)
            for name in names:
                i = key.joints.find(name)
                if i >= 0:
                    key.joints.remove(i)
            status.say(context.scene, f"Key at frame {key.frame}: {len(key.joints)} bone override(s) left")

        return _attempt(self, context, work)


class UNBLOCK_OT_show_action(bpy.types.Operator):
    """Make the active armature play its blocking action or its loaded result"""

    bl_idname = "unblock.show_action"
    bl_label = "Show"
    bl_options = {"REGISTER", "UNDO"}

    which: EnumProperty(items=[("BLOCKING", "Blocking", "The action that was sent"), ("RESULT", "Result", "SHOT.detailed")])

    def execute(self, context):
        def work():
            obj = loop.require_armature(context.active_object)
            if self.which == "BLOCKING":
                action = settings.blocking_action(obj)
            else:
                action = bpy.data.actions.get(context.scene.unblock.shot + RESULT_SUFFIX)
            if action is None:
                raise ShotError(f"'{obj.name}' has no {self.which.lower()} action to show")
            actions.assign(obj, action, actions.slot_of(action))
            status.say(context.scene, f"'{obj.name}' plays {action.name}")

        return _attempt(self, context, work)


CLASSES = (
    UNBLOCK_OT_send,
    UNBLOCK_OT_load_result,
    UNBLOCK_OT_detail_now,
    UNBLOCK_OT_refresh_keys,
    UNBLOCK_OT_set_bone_tolerance,
    UNBLOCK_OT_clear_bone_tolerance,
    UNBLOCK_OT_show_action,
)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
