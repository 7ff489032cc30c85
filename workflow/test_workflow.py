"""Unit tests of the workflow's Python helpers (no Snakemake, no fluidrec needed).

    python3 -m unittest discover -s workflow -p 'test_*.py'

(.ci/workflow runs them first.)
"""

import contextlib
import io
import json
import os
import stat
import sys
import tempfile
import unittest
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_results as cr  # noqa: E402
import fluidrec_plan as fp  # noqa: E402


class ChunkRanges(unittest.TestCase):
    def test_cover_contiguously_and_never_exceed_the_chunk(self):
        for n in range(1, 130):
            for chunk in (1, 2, 7, 20, 64, 200):
                ranges = fp.chunk_ranges(n, chunk)
                self.assertEqual(ranges[0][0], 0)
                self.assertEqual(ranges[-1][1], n)
                for (a, b), (c, _) in zip(ranges, ranges[1:]):
                    self.assertEqual(b, c)
                sizes = [b - a for a, b in ranges]
                self.assertEqual(len(ranges), -(-n // chunk))
                self.assertLessEqual(max(sizes), chunk)
                self.assertLessEqual(max(sizes) - min(sizes), 1, (n, chunk, ranges))

    def test_examples(self):
        self.assertEqual(fp.chunk_ranges(60, 20), [(0, 20), (20, 40), (40, 60)])
        self.assertEqual(fp.chunk_ranges(61, 20), [(0, 15), (15, 30), (30, 45), (45, 61)])
        self.assertEqual(fp.chunk_ranges(5, 20), [(0, 5)])

    def test_refusals(self):
        with self.assertRaises(ValueError):
            fp.chunk_ranges(10, 0)
        with self.assertRaises(ValueError):
            fp.chunk_ranges(0, 10)


class Flags(unittest.TestCase):
    def test_as_flags(self):
        self.assertEqual(fp.as_flags(None), [])
        self.assertEqual(fp.as_flags("--fps 30 --light '1,2,3'"), ["--fps", "30", "--light", "1,2,3"])
        self.assertEqual(fp.as_flags(["--stride", 2]), ["--stride", "2"])
        with self.assertRaises(ValueError):
            fp.as_flags({"fps": 30})

    def test_stride(self):
        self.assertEqual(fp.stride_of([]), 1)
        self.assertEqual(fp.stride_of(["--fps", "30", "--stride", "3"]), 3)
        self.assertEqual(fp.stride_of(["--stride=4"]), 4)
        with tempfile.TemporaryDirectory() as d:
            toml = Path(d, "c.toml")
            toml.write_text("stride = 5\nfps = 30.0\n")
            self.assertEqual(fp.stride_of(["--config", str(toml)]), 5)
            self.assertEqual(fp.stride_of([f"--config={toml}", "--stride", "2"]), 2)  # flags win
            toml.write_text("fps = 30.0\n")
            self.assertEqual(fp.stride_of(["--config", str(toml)]), 1)
        with self.assertRaises(ValueError):
            fp.stride_of(["--stride"])

    def test_owned_flags_are_refused(self):
        for flag in ("--out", "--threads=2", "--force", "--plan", "--overlap", "--quiet"):
            with self.assertRaises(ValueError):
                fp.check_flags("v", [flag], chunked=False)
        fp.check_flags("v", ["--frames", "0..10"], chunked=False)
        with self.assertRaises(ValueError):
            fp.check_flags("v", ["--frames", "0..10"], chunked=True)

    def test_mem_mb(self):
        self.assertEqual(fp.mem_mb(143288800, 1.25, 512), 683)
        self.assertEqual(fp.mem_mb(0, 1.25, 512), 512)
        self.assertEqual(fp.mem_mb(2**20, 1.0, 0), 1)


class Plan(unittest.TestCase):
    def fake(self, body):
        d = tempfile.mkdtemp()
        self.addCleanup(lambda: __import__("shutil").rmtree(d))
        path = Path(d, "fluidrec")
        path.write_text("#!/bin/sh\n" + body + "\n")
        path.chmod(path.stat().st_mode | stat.S_IXUSR)
        return str(path)

    def test_reads_the_json_and_caches_it(self):
        counter = tempfile.NamedTemporaryFile(delete=False)
        self.addCleanup(os.unlink, counter.name)
        plan = {"frames": 10, "video_frames": 30, "cols": 64, "rows": 48, "memory_bytes": 123, "threads": 2}
        exe = self.fake(f"echo x >> {counter.name}\necho '{json.dumps(plan)}'")
        for _ in range(3):
            self.assertEqual(fp.plan([exe, "reconstruct", "v.mkv", "--out", "o"]), plan)
        self.assertEqual(Path(counter.name).read_text().count("x"), 1)

    def test_failures_say_what_ran(self):
        with self.assertRaisesRegex(fp.PlanError, r"exit 2\)[:\s]+no such video"):
            fp.plan([self.fake("echo 'no such video' >&2; exit 2"), "reconstruct", "a"])
        with self.assertRaisesRegex(fp.PlanError, "no single JSON"):
            fp.plan([self.fake("echo hello"), "reconstruct", "b"])
        with self.assertRaisesRegex(fp.PlanError, "memory_bytes"):
            fp.plan([self.fake('echo \'{"frames": 1, "video_frames": 1, "threads": 1}\''), "reconstruct", "c"])
        with self.assertRaisesRegex(fp.PlanError, "cannot run"):
            fp.plan(["/nonexistent/fluidrec", "reconstruct", "d"])


def compare(*args):
    with contextlib.redirect_stdout(io.StringIO()):
        return cr.main(list(args))


class Compare(unittest.TestCase):
    def tree(self, timings, simulate, html_seconds, extra=None, pid=1):
        d = Path(tempfile.mkdtemp())
        self.addCleanup(lambda: __import__("shutil").rmtree(d))
        run = {"input": {"name": "videos/a.mkv"}, "timings": {"guide": timings},
               "frames": [{"index": 0, "simulate_seconds": simulate, "steps": 4}]}
        (d / "run.json").write_text(json.dumps(run))
        (d / "preview").mkdir()
        (d / "preview" / "index.html").write_text(
            "<p>x</p><table><tr><th>stage</th><th>seconds</th></tr>"
            f"<tr><td>guide</td><td>{html_seconds}</td></tr></table><p>y</p>")
        (d / "preview" / "time.png").write_bytes(os.urandom(16))
        (d / "heights").mkdir()
        (d / "heights" / "0000.npy").write_bytes(b"\x93NUMPY" + (extra or b""))
        (d / "mesh").mkdir()
        (d / "mesh" / ".fluidrec-result").write_text(json.dumps({"tool": "fluidrec", "pid": pid}))
        (d / "logs").mkdir()
        (d / "logs" / "x.log").write_text(str(os.urandom(4)))
        return str(d)

    def test_timings_do_not_count(self):
        a = self.tree(1.0, 0.1, "1.00", pid=1)
        b = self.tree(2.0, 0.2, "2.00", pid=2)
        self.assertEqual(compare(a, b, "--skip-dir", "logs"), 0)
        self.assertEqual(compare(a, b), 1)  # the logs differ

    def test_content_counts(self):
        a = self.tree(1.0, 0.1, "1.00")
        self.assertEqual(compare(a, self.tree(1.0, 0.1, "1.00", extra=b"1"), "--skip-dir", "logs"), 1)
        b = self.tree(1.0, 0.1, "1.00")
        run = json.loads(Path(b, "run.json").read_text())
        run["frames"][0]["steps"] = 5
        Path(b, "run.json").write_text(json.dumps(run))
        self.assertEqual(compare(a, b, "--skip-dir", "logs"), 1)
        c = self.tree(1.0, 0.1, "1.00")
        Path(c, "heights", "0001.npy").write_bytes(b"")
        self.assertEqual(compare(a, c, "--skip-dir", "logs"), 1)


if __name__ == "__main__":
    unittest.main()
