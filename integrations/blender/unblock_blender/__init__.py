"""unblock for Blender: block in Blender, get the detailed action back without leaving it.

Sends the active armature's blocking (its action's keyframed frames are the keys) and a sidecar
into a folder that `unblock watch` watches, or details it at once with the `unblock` binary, and
loads `WATCH/detailed/SHOT.bvh` back onto the same armature as the action `SHOT.detailed`.

Modules: `settings` (scene.unblock, preferences), `ops` (bpy.ops.unblock.*), `ui` (the panel),
`handlers` (send on save, auto-load timer), `loop` (send, load, detail runs), `bvh` (armature <->
BVH), `actions` (actions on Blender 3.4 to 5.x), `shot` (the watch folder's files), `status`
(what the panel shows). Installs as a legacy add-on (bl_info, Blender 3.4 to 4.1) and as an
extension (blender_manifest.toml, 4.2 and later), from the zip `unblock blender-addon` writes.
"""

bl_info = {
    "name": "unblock",
    "author": "unblock developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D View and Dope Sheet > Sidebar > unblock",
    "description": "Send blocking to unblock and load the detailed action back onto the same armature",
    "category": "Animation",
}

from . import handlers, ops, settings, ui  # noqa: E402

_MODULES = (settings, ops, ui, handlers)


def register():
    for module in _MODULES:
        module.register()


def unregister():
    for module in reversed(_MODULES):
        module.unregister()
