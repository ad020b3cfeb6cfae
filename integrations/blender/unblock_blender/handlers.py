"""Owns: what happens without a click. Send on save (`save_post`, kept across file loads with
@persistent), and auto-load: a `bpy.app.timers` timer that, every 0.5 s while some scene has
auto-load on, compares the result's modification time with the last one seen and loads it when
it changed (no busy loop: the timer unregisters itself when auto-load is off everywhere).
"""

import bpy
from bpy.app.handlers import persistent

from . import loop, shot, status
from .shot import ShotError

AUTO_LOAD_INTERVAL_S = 0.5

_seen = {}  # scene name -> (result mtime, error file mtime) last acted on


def _stamp(scene):
    paths = loop.paths_for(scene, write=False)
    return (shot.mtime(paths.result), shot.mtime(paths.error))


def _armature(scene):
    """The armature the scene's shot belongs to: the active one, else the one last sent."""
    layer = bpy.context.view_layer if bpy.context.scene == scene else None
    obj = layer.objects.active if layer is not None else None
    return obj if obj is not None and obj.type == "ARMATURE" else scene.unblock.armature


def auto_load_tick():
    """Timer: loads each auto-loading scene's result that changed on disk."""
    watching = False
    for scene in bpy.data.scenes:
        if not scene.unblock.auto_load:
            continue
        watching = True
        try:
            stamp = _stamp(scene)
        except ShotError:
            continue
        if _seen.get(scene.name_full) == stamp:
            continue
        _seen[scene.name_full] = stamp
        if stamp[0] is None and stamp[1] is None:
            continue
        try:
            loop.load_result(scene, _armature(scene))
        except ShotError as e:
            status.say(scene, str(e), is_error=True)
    return AUTO_LOAD_INTERVAL_S if watching else None


def auto_load_changed(scene):
    """Auto-load was switched: start from the result on disk now, and (re)start the timer."""
    if scene.unblock.auto_load:
        try:
            _seen[scene.name_full] = _stamp(scene)
        except ShotError:
            _seen.pop(scene.name_full, None)
        _start_timer()


def _start_timer():
    if not bpy.app.timers.is_registered(auto_load_tick):
        bpy.app.timers.register(auto_load_tick, first_interval=AUTO_LOAD_INTERVAL_S, persistent=True)


@persistent
def send_on_save(*_args):
    scene = bpy.context.scene
    if scene is None or not scene.unblock.auto_send:
        return
    try:
        loop.send(scene, _armature(scene))
    except ShotError as e:
        status.say(scene, f"Send on save: {e}", is_error=True)


@persistent
def file_loaded(*_args):
    """A file was opened: forget the old file's runs and messages; watch its auto-load scenes."""
    loop.stop_all()
    status.forget_all()
    _seen.clear()
    for scene in bpy.data.scenes:
        if scene.unblock.auto_load:
            auto_load_changed(scene)


def register():
    bpy.app.handlers.save_post.append(send_on_save)
    bpy.app.handlers.load_post.append(file_loaded)


def unregister():
    for handlers, fn in ((bpy.app.handlers.save_post, send_on_save), (bpy.app.handlers.load_post, file_loaded)):
        if fn in handlers:
            handlers.remove(fn)
    for timer in (auto_load_tick, loop.poll_runs):
        if bpy.app.timers.is_registered(timer):
            bpy.app.timers.unregister(timer)
    loop.stop_all()
