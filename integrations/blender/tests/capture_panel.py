"""Draws the add-on's panel in a real Blender window and saves it as a PNG (docs/blender_panel.png):

    apt-get install -y xvfb xdotool   # once
    xvfb-run -s "-screen 0 1600x1400x24" blender --factory-startup --window-geometry 0 0 1600 1400 \
        --python integrations/blender/tests/capture_panel.py -- docs/blender_panel.png

The scene is test_addon.py's: Rigify's metarig blocked from samples/walk.bvh, with a per-key and
a per-bone tolerance, sent, detailed with the real binary and loaded. The 3D view's sidebar, at
its default width, is put on the "unblock" tab (from Python on 4.x; on 3.4, which cannot, by
Ctrl+wheel over the tabs and a click, through xdotool); the screenshot is cropped to it. Exits 1
if drawing the panel raised.
"""

import os
import subprocess
import sys
import tempfile

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import test_addon  # noqa: E402

OUT = os.path.abspath(sys.argv[sys.argv.index("--") + 1])
TMP = tempfile.mkdtemp(prefix="unblock-blender-capture-")
draw_errors = []


def window():
    return bpy.context.window_manager.windows[0]


def view3d():
    for area in window().screen.areas:
        if area.type == "VIEW_3D":
            return area
    raise RuntimeError("no 3D view in the startup layout")


def set_up():
    zip_path = os.path.join(TMP, "unblock_blender.zip")
    test_addon.unblock("blender-addon", "--out", zip_path)
    package = test_addon.install(zip_path, os.path.join(TMP, "user"))
    panel = bpy.types.UNBLOCK_PT_view3d
    draw = panel.draw

    def recording_draw(self, context):
        try:
            draw(self, context)
        except Exception as e:  # noqa: BLE001 - any error in drawing fails the capture
            draw_errors.append(repr(e))
            raise

    panel.draw = recording_draw
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    scene = bpy.context.scene
    addon_bvh = __import__(package + ".bvh", fromlist=["bvh"])
    obj, frames = test_addon.make_blocking(addon_bvh, scene)
    for fc in __import__(package + ".actions", fromlist=["actions"]).fcurves(obj):
        for point in fc.keyframe_points:
            point.interpolation = "CONSTANT"
    s = scene.unblock
    s.watch_dir = os.path.join(TMP, "shots")
    os.makedirs(s.watch_dir)
    bpy.context.preferences.addons[package].preferences.binary = test_addon.BINARY
    bpy.ops.unblock.refresh_keys()
    s.keys[2].use_tolerance, s.keys[2].tolerance = True, 0.9
    for bone in obj.pose.bones if "select" in bpy.types.PoseBone.bl_rna.properties else obj.data.bones:
        bone.select = bone.name in ("thigh.L", "shin.L")
    s.active_key, s.bone_tolerance = 1, 0.97
    bpy.ops.unblock.set_bone_tolerance()
    s.auto_load = True
    bpy.ops.unblock.detail_now(wait=True)
    scene.frame_set(frames[1])

    area = view3d()
    space = area.spaces.active
    space.show_region_ui = True
    return 1.0  # let the window draw the sidebar


def sidebar():
    return next(r for r in view3d().regions if r.type == "UI")


def to_screen(region, x, y):
    """Screen pixel (from the top left, as xdotool counts) of point (x, y) of `region` (from its bottom left)."""
    return region.x + x, window().height - (region.y + y)


def xdotool(*steps):
    """Runs xdotool commands one by one, 0.3 s apart, beside Blender's event loop (which must keep
    running to see them)."""
    script = "; sleep 0.3; ".join("xdotool " + " ".join(map(str, step)) for step in steps)
    subprocess.Popen(["bash", "-c", script])


def open_tab():
    """Picks the "unblock" tab: from Python on Blender 4+, else with Ctrl+wheel and a click on it."""
    region = sidebar()
    if hasattr(region, "active_panel_category"):
        region.active_panel_category = "unblock"
    else:
        x, y = to_screen(region, region.width - 10, region.height - 150)
        empty_x, empty_y = to_screen(region, region.width // 2, 40)  # below the panels
        hover = [("mousemove", x - dx, y) for dx in range(200, -1, -20)]
        # Blender takes events only after a first click in its window (none has focus under Xvfb).
        xdotool(("mousemove", empty_x, empty_y), ("click", 1), *hover, ("keydown", "ctrl"), ("click", 5), ("keyup", "ctrl"), ("click", 1))
    return 6.0


def capture():
    full = os.path.join(TMP, "window.png")
    with bpy.context.temp_override(window=window()):
        bpy.ops.screen.screenshot(filepath=full)
    area = view3d()
    region = next(r for r in area.regions if r.type == "UI")
    image = bpy.data.images.load(full)
    width, height = image.size
    pixels = list(image.pixels)
    x0, y0, w, h = region.x, region.y, region.width, region.height
    crop = bpy.data.images.new("panel", w, h, alpha=True)
    rows = []
    for y in range(y0, y0 + h):
        start = (y * width + x0) * 4
        rows.extend(pixels[start:start + w * 4])
    crop.pixels = rows
    crop.filepath_raw = OUT
    crop.file_format = "PNG"
    crop.save()
    print(f"wrote {OUT} ({w}x{h} of a {width}x{height} window)")
    if draw_errors:
        print("drawing the panel failed:", *draw_errors, sep="\n")
    os._exit(1 if draw_errors else 0)


def set_up_in_view():
    area = view3d()
    region = next(r for r in area.regions if r.type == "WINDOW")
    with bpy.context.temp_override(window=window(), area=area, region=region):
        return set_up()


STEPS = [set_up_in_view, open_tab, capture]


def step():
    try:
        return STEPS.pop(0)()
    except Exception:
        import traceback

        traceback.print_exc()
        os._exit(1)
    return None


bpy.app.timers.register(step, first_interval=1.0)
