# Imports each file given after `--` into an empty Blender scene with the importer a user
# gets from File > Import (the C++ OBJ importer when the build has it, else the Python one;
# the PLY importer of this version) and prints one line per file:
#   BBOX <path> <importer> xmin ymin zmin xmax ymax zmax
# in Blender's world coordinates (z up). Run: blender -b --factory-startup --python this -- FILES
import sys
import bpy
from mathutils import Vector


def has_op(name):
    mod, op = name.split(".")
    try:
        getattr(getattr(bpy.ops, mod), op).get_rna_type()
        return True
    except (AttributeError, KeyError):
        return False


def importers(path):
    if path.endswith(".obj"):
        names = ["wm.obj_import", "import_scene.obj"]
    elif path.endswith(".ply"):
        names = ["wm.ply_import", "import_mesh.ply"]
    else:
        raise SystemExit("unknown file type: " + path)
    found = [n for n in names if has_op(n)]
    if not found:
        raise SystemExit("no importer for " + path + " in Blender " + bpy.app.version_string)
    return found


def bbox(path, op):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod, name = op.split(".")
    getattr(getattr(bpy.ops, mod), name)(filepath=path)
    lo = Vector((float("inf"),) * 3)
    hi = Vector((float("-inf"),) * 3)
    count = 0
    for ob in bpy.context.scene.objects:
        if ob.type != "MESH":
            continue
        for v in ob.data.vertices:
            w = ob.matrix_world @ v.co
            lo = Vector(map(min, lo, w))
            hi = Vector(map(max, hi, w))
            count += 1
    if count == 0:
        raise SystemExit("nothing imported from " + path)
    return lo, hi


files = sys.argv[sys.argv.index("--") + 1:]
print("BLENDER", bpy.app.version_string)
for path in files:
    # Every importer this build has for the format (both OBJ importers of 3.x).
    for op in importers(path):
        lo, hi = bbox(path, op)
        print("BBOX", path, op, *("%.6f" % c for c in (*lo, *hi)))
sys.stdout.flush()
