# Example config of fluidrec's Snakemake workflow (workflow/Snakefile).
# Copy it, list your videos, and run from the folder the paths are relative to:
#   snakemake -s workflow/Snakefile --configfile my.yaml --cores 8
# Relative paths (videos, out, fluidrec) are relative to that working directory.

# The fluidrec binary [default: fluidrec on PATH].
fluidrec: fluidrec

# --threads of every job, and the cores it asks for (fluidrec's results do not
# depend on it; run.json records it, so keep it fixed to compare two runs).
threads: 4

# Output root: {out}/{video}/result is each video's result folder.
out: results

# A chunk is guided from `overlap` frames before its first frame (they are
# dropped from the chunk), so the fluid is settled into the waves by then.
overlap: 8

# Memory asked per job: fluidrec's --plan estimate × memory_margin
# + memory_base_mb (what runs beside fluidrec: on Slurm two Snakemake processes
# of ~150 MiB each, the shell, ffmpeg). See README.md for the measured figures.
memory_margin: 1.25
memory_base_mb: 512

# Wall time per job in minutes (Slurm's --time; ignored locally).
runtime:
  reconstruct: 240
  stitch: 30
  mesh: 60

# Flags for every video's reconstruct, before each video's own `flags`.
# The workflow sets --out, --threads, --quiet, --force, --plan, --overlap (and
# --frames for chunked videos) itself.
reconstruct_flags: []

# Also mesh every result (fluidrec mesh; writes {out}/{video}/result/mesh/).
mesh: true
mesh_flags: []

# Keep the chunk result folders after stitching (false: Snakemake deletes them
# once the stitch has run).
keep_chunks: true

# A chunk length (frames) for every video that does not set its own; leave
# unset (or null) to reconstruct videos whole unless they say `chunk`.
# chunk: 500

videos:
  # name (a folder name: letters, digits, _ . -): path, or a mapping
  harbour: videos/harbour.mp4
  river:
    path: videos/river_frames        # a folder of PNG frames
    flags: ["--fps", "30", "--downscale", "2"]
  storm:
    path: videos/storm.mkv
    chunk: 600                        # frames per chunk (after --stride)
    flags: "--sun-azimuth 120 --sun-elevation 35"   # a string is split like a shell
    mesh_flags: ["--cube-size", "0.75"]
