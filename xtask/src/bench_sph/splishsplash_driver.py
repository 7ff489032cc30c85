"""fluidrec's `cargo xtask bench sph`: one SPlisHSPlasH dam break, timed step by step.

Usage: python driver.py CONFIG.json. The config names the scene file, the output folder, the
simulated seconds and the result file. The simulator's own no-GUI loop runs the scene; a
time-step callback records the wall clock after every step, so a step's wall time is the
time between two callbacks (the first also holds the deferred initialisation, and falls in
the warm-up)."""
import json
import sys
import time

import pysplishsplash as sph


def main():
    with open(sys.argv[1]) as f:
        cfg = json.load(f)
    base = sph.Exec.SimulatorBase()
    base.init(useGui=False, sceneFile=cfg["scene"], outputDir=cfg["output_dir"])
    base.setValueFloat(base.STOP_AT, float(cfg["seconds"]))
    base.initSimulation()
    tm = sph.TimeManager.getCurrent()
    steps = []
    last = [time.perf_counter(), tm.getTime()]

    def on_step():
        now, t = time.perf_counter(), tm.getTime()
        steps.append([last[1], now - last[0], t - last[1]])
        last[0], last[1] = now, t

    base.setTimeStepCB(on_step)
    last[0] = time.perf_counter()
    base.runSimulation()
    sim = sph.Simulation.getCurrent()
    fluid = sim.getFluidModel(0)
    n = fluid.numActiveParticles()
    rho0 = fluid.getDensity0()
    # Volume-map boundaries (Bender et al. 2019) have no particles.
    boundary = sum(getattr(sim.getBoundaryModel(i), "numberOfParticles", lambda: 0)()
                   for i in range(sim.numberOfBoundaryModels()))
    result = {
        "steps": steps,
        "positions": [[float(c) for c in fluid.getPosition(i)] for i in range(n)],
        "velocities": [[float(c) for c in fluid.getVelocity(i)] for i in range(n)],
        "densities": [float(fluid.getDensity(i)) for i in range(n)],
        "rest_density": float(rho0),
        "boundary_particles": boundary,
    }
    with open(cfg["result"], "w") as f:
        json.dump(result, f)
    base.cleanup()


main()
