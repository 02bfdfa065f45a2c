"""MuJoCo side of benches/run_plant.sh: mj_step on the landing gear of landing_gear.xml standing
with four feet on the 20 degree slope, the same state the criterion bench `plant` times.

Prints one line `mujoco <integrator> <steps/s> steps/s <us> us/simulated-second-ms` per integrator
(best of several repeats: the machine is shared). Never part of the test suite.
"""

import math
import sys
import time
from pathlib import Path

import mujoco

LANDING = [math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2,
           math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2]


def standing(model):
    data = mujoco.MjData(model)
    data.qpos[7:15] = LANDING
    data.ctrl[:] = LANDING
    mujoco.mj_step(model, data, nstep=4000)
    feet = {model.geom(f"{leg}_foot").id for leg in ("lf", "rf", "lb", "rb")}
    touching = {g for c in data.contact[: data.ncon] for g in (c.geom1, c.geom2)} & feet
    if len(touching) != 4:
        sys.exit(f"mujoco: not standing on the slope ({len(touching)} feet in contact)")
    return data


def main():
    model = mujoco.MjModel.from_xml_path(str(Path(__file__).with_name("landing_gear.xml")))
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    for name, integ in (("euler", mujoco.mjtIntegrator.mjINT_EULER),
                        ("implicitfast", mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
                        ("rk4", mujoco.mjtIntegrator.mjINT_RK4)):
        model.opt.integrator = integ
        best = math.inf
        for _ in range(repeats):
            data = standing(model)
            t0 = time.process_time()
            mujoco.mj_step(model, data, nstep=steps)
            best = min(best, time.process_time() - t0)
        rate = steps / best
        print(f"mujoco {name} {rate:.0f} steps/s {1e6 * best / steps * 1000:.0f} us per simulated s"
              f" (mujoco {mujoco.__version__}, {steps} steps, best of {repeats}, CPU time)")


if __name__ == "__main__":
    main()
