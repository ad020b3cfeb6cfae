"""Owns: reading and writing an armature's action the same way on every Blender from 3.4 to 5.x:
the keyframed frames of the action an object plays, a new action of dense pose keys, and
assigning an action to an object.

Blender 4.4 made every action slotted: its F-curves live in a channelbag per slot, inside a
keyframe strip of a layer, and assigning an action to an object in a script must also assign
the slot. 5.0 removed the old `Action.fcurves`. Before 4.4 an action is one list of F-curves.
"""

import bpy

SLOTTED = "slots" in bpy.types.Action.bl_rna.properties

POSE_BONES = 'pose.bones["'


def _channels(action, slot):
    """The F-curve container (with `.fcurves` and `.groups`) of `action` for `slot`, or None."""
    if not SLOTTED:
        return action
    if slot is None:
        return None
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(slot)
            if bag is not None:
                return bag
    return None


def playing(obj):
    """The action `obj` plays, or None."""
    data = obj.animation_data
    return data.action if data else None


def fcurves(obj):
    """The F-curves of the action `obj` plays (for its slot from 4.4 on); empty without one."""
    action = playing(obj)
    if action is None:
        return []
    slot = obj.animation_data.action_slot if SLOTTED else None
    if SLOTTED and slot is None and len(action.slots) == 1:
        slot = action.slots[0]
    bag = _channels(action, slot)
    return list(bag.fcurves) if bag is not None else []


def key_frames(obj):
    """Sorted whole frames holding a keyframe of any of `obj`'s pose bones, whatever the
    interpolation (constant, linear or Bézier)."""
    frames = set()
    for fc in fcurves(obj):
        if fc.data_path.startswith(POSE_BONES):
            frames.update(round(k.co.x) for k in fc.keyframe_points)
    return sorted(frames)


def new_action(name, obj):
    """A new action named `name` (Blender may suffix it) and its F-curve container, with a slot
    for `obj` from 4.4 on."""
    action = bpy.data.actions.new(name)
    if not SLOTTED:
        return action, action, None
    slot = action.slots.new(id_type="OBJECT", name=obj.name)
    strip = action.layers.new("Layer").strips.new(type="KEYFRAME")
    return action, strip.channelbag(slot, ensure=True), slot


_LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


def add_curve(channels, data_path, index, group, frames, values):
    """One linear F-curve through (frames[i], values[i]), in bone group `group`."""
    if SLOTTED:
        fc = channels.fcurves.new(data_path, index=index)
        fc.group = channels.groups.get(group) or channels.groups.new(group)
    else:
        fc = channels.fcurves.new(data_path, index=index, action_group=group)
    points = fc.keyframe_points
    points.add(len(frames))
    points.foreach_set("co", [c for pair in zip(frames, values) for c in pair])
    points.foreach_set("interpolation", [_LINEAR] * len(frames))
    fc.update()
    return fc


def assign(obj, action, slot=None):
    """Makes `obj` play `action` (and its slot `slot`, 4.4+)."""
    if obj.animation_data is None:
        obj.animation_data_create()
    obj.animation_data.action = action
    if SLOTTED:
        obj.animation_data.action_slot = slot if slot is not None else action.slots[0]


def slot_of(action):
    """The slot an action made by `new_action` plays through (None before 4.4)."""
    return action.slots[0] if SLOTTED and len(action.slots) else None
