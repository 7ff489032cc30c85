"""`cargo xtask bench sph`'s SPlisHSPlasH run (pysplishsplash 2.19, headless).

Usage: python splishsplash_bench.py CONFIG.json OUT.json

CONFIG holds the dam break (block and tank corners, particle radius, method, times); OUT gets
per-step wall times and step sizes of the timed window, the particle mass, and the fluid
positions every tenth timed step and at the end (the bench measures their density error with
the same ruler as for the other solvers).
"""
import json
import os
import sys
import time

import pysplishsplash as sph


def main():
    cfg = json.load(open(sys.argv[1]))
    out_path = sys.argv[2]
    work = os.path.dirname(os.path.abspath(out_path))
    lo, hi = cfg["tank_min"], cfg["tank_max"]
    centre = [(a + b) / 2 for a, b in zip(lo, hi)]
    size = [b - a for a, b in zip(lo, hi)]
    models = os.path.join(os.path.dirname(sys.executable), "data", "models")
    scene = {
        "Configuration": {
            "particleRadius": cfg["radius"],
            "numberOfStepsPerRenderUpdate": 1,
            "density0": 1000,
            "simulationMethod": cfg["method"],
            "gravitation": [0, 0, -9.81],
            "timeStepSize": cfg["max_dt"],
            "cflMethod": cfg["cfl_method"],
            "cflFactor": 0.4,
            "cflMaxTimeStepSize": cfg["max_dt"],
            "maxIterations": 100,
            "maxError": 0.1,
            "maxIterationsV": 100,
            "maxErrorV": 0.1,
            "stiffness": 50000,
            "exponent": 7,
            "enableDivergenceSolver": True,
            "boundaryHandlingMethod": 0,
            "stopAt": cfg["seconds"],
        },
        "Materials": [{"id": "Fluid", "viscosity": 0.01, "viscosityMethod": 1}],
        "RigidBodies": [
            {
                "geometryFile": os.path.join(models, "UnitBox.obj"),
                "translation": centre,
                "rotationAxis": [1, 0, 0],
                "rotationAngle": 0,
                "scale": size,
                "color": [0.1, 0.4, 0.6, 1.0],
                "isDynamic": False,
                "isWall": True,
                "mapInvert": True,
                "mapThickness": 0.0,
                "mapResolution": [20, 20, 20],
            }
        ],
        "FluidBlocks": [
            {
                "denseMode": 0,
                "start": cfg["block_min"],
                "end": cfg["block_max"],
                "translation": [0, 0, 0],
                "scale": [1, 1, 1],
            }
        ],
    }
    scene_path = os.path.join(work, "scene.json")
    with open(scene_path, "w") as f:
        json.dump(scene, f)
    base = sph.Exec.SimulatorBase()
    base.init(useGui=False, sceneFile=scene_path, outputDir=work)
    state = {"walls": [], "dts": [], "samples": [], "total": 0, "peak": 0.0, "last": None, "t": 0.0}

    def fluid():
        return sph.Simulation.getCurrent().getFluidModel(0)

    def sample():
        fm = fluid()
        n = fm.numActiveParticles()
        state["samples"].append([[float(c) for c in fm.getPosition(i)] for i in range(n)])
        speed = max(sum(float(c) ** 2 for c in fm.getVelocity(i)) ** 0.5 for i in range(n))
        state["peak"] = max(state["peak"], speed)
        state["particles"] = n
        state["mass"] = float(fm.getMass(0))
        state["boundary"] = sph.Simulation.getCurrent().getBoundaryModel(0).numberOfParticles()

    # Called after every step; the time between the end of one call and the start of the
    # next is the step's own.
    def after_step():
        now = time.perf_counter()
        tm = sph.TimeManager.getCurrent()
        t = float(tm.getTime())
        dt = t - state["t"]
        state["t"] = t
        if state["last"] is not None and t - dt >= cfg["warmup"]:
            state["walls"].append(now - state["last"])
            state["dts"].append(dt)
            if len(state["walls"]) % 10 == 0:
                sample()
        state["total"] += 1
        state["last"] = time.perf_counter()

    base.setTimeStepCB(after_step)
    base.run()
    # run() ends with cleanup: the fluid model is gone; sample() was called along the way.
    walls, dts, samples = state["walls"], state["dts"], state["samples"]
    total, peak = state["total"], state["peak"]
    with open(out_path, "w") as f:
        json.dump(
            {
                "particles": state["particles"],
                "boundary_particles": state["boundary"],
                "mass": state["mass"],
                "walls": walls,
                "dts": dts,
                "total_steps": total,
                "peak_speed": peak,
                "samples": samples,
            },
            f,
        )


if __name__ == "__main__":
    main()
