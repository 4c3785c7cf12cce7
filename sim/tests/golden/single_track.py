"""Golden values of CommonRoad's single-track model for sim/tests/single_track.rs.

Evaluates `vehicle_dynamics_st` of the `commonroad-vehicle-models` package (PyPI, version 3.0.2) on
random states and inputs, and integrates one closed-loop trajectory with classical Runge-Kutta steps, for
AutoRally's parameters as evoadapt's `SingleTrackParams` defaults give them. Rerun after changing either:

    pip install commonroad-vehicle-models==3.0.2
    python3 sim/tests/golden/single_track.py > sim/tests/golden/single_track.json
"""

import json
import math
import random
from types import SimpleNamespace

from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

WHEELBASE = 0.570
COG_TO_FRONT = 0.34
MU = 1.0
CORNERING_STIFFNESS = 4.0  # per unit load, 1/rad: the slope of AutoRally's tyre curve (B = 4, C = 1)

# Exactly the arithmetic of VehicleParams::single_track (lr = wheelbase - cog_to_front, a_max the larger
# of max_accel 2 and max_brake 4).
model = {
    "mu": MU,
    "c_sf": CORNERING_STIFFNESS,
    "c_sr": CORNERING_STIFFNESS,
    "lf": COG_TO_FRONT,
    "lr": WHEELBASE - COG_TO_FRONT,
    "h": 0.12,
    "m": 21.7562,
    "i_z": 1.124,
    "steering_min": -math.radians(21.0),
    "steering_max": math.radians(21.0),
    "steering_v_min": -8.0,
    "steering_v_max": 8.0,
    "v_min": 0.0,
    "v_max": 10.0,
    "v_switch": 7.0,
    "a_max": 4.0,
}

p = SimpleNamespace(
    tire=SimpleNamespace(p_dy1=model["mu"], p_ky1=-model["c_sf"] * model["mu"]),
    a=model["lf"],
    b=model["lr"],
    h_s=model["h"],
    m=model["m"],
    I_z=model["i_z"],
    steering=SimpleNamespace(
        min=model["steering_min"], max=model["steering_max"], v_min=model["steering_v_min"], v_max=model["steering_v_max"]
    ),
    longitudinal=SimpleNamespace(
        v_min=model["v_min"], v_max=model["v_max"], v_switch=model["v_switch"], a_max=model["a_max"]
    ),
)

rng = random.Random(20261222)
samples = []
for i in range(1000):
    # A quarter below 0.1 m/s, where the model switches to its kinematic form; speeds and inputs beyond the
    # limits, so that the constraints act.
    v = rng.uniform(-0.1, 0.1) if i % 4 == 0 else rng.uniform(0.1, 12.0)
    x = [
        rng.uniform(-50.0, 50.0),
        rng.uniform(-50.0, 50.0),
        rng.uniform(-0.45, 0.45),
        v,
        rng.uniform(-math.pi, math.pi),
        rng.uniform(-4.0, 4.0),
        rng.uniform(-0.5, 0.5),
    ]
    u = [rng.uniform(-12.0, 12.0), rng.uniform(-6.0, 6.0)]
    samples.append({"x": x, "u": u, "f": [float(v) for v in vehicle_dynamics_st(x, u, p)]})


def rk4(x, u, dt):
    def along(x, k, h):
        return [xi + h * ki for xi, ki in zip(x, k)]

    k1 = vehicle_dynamics_st(x, u, p)
    k2 = vehicle_dynamics_st(along(x, k1, 0.5 * dt), u, p)
    k3 = vehicle_dynamics_st(along(x, k2, 0.5 * dt), u, p)
    k4 = vehicle_dynamics_st(along(x, k3, dt), u, p)
    return [xi + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


G = 9.81


def stiffness(v):
    """evoadapt's bound on the lateral modes' eigenvalues at speed v (single_track::stiffness)."""
    v = max(abs(v), 0.1)
    lf, lr, h, m, i_z, mu = model["lf"], model["lr"], model["h"], model["m"], model["i_z"], model["mu"]
    c_sf, c_sr = model["c_sf"], model["c_sr"]

    def bound(a):
        front = G * lr - a * h
        rear = G * lf + a * h
        yaw_yaw = -mu * m / (v * i_z * (lr + lf)) * (lf**2 * c_sf * front + lr**2 * c_sr * rear)
        yaw_slip = mu * m / (i_z * (lr + lf)) * (lr * c_sr * rear - lf * c_sf * front)
        slip_yaw = abs(mu / (v**2 * (lr + lf)) * (c_sr * rear * lr - c_sf * front * lf)) + 1.0
        slip_slip = -mu / (v * (lr + lf)) * (c_sr * rear + c_sf * front)
        return max(abs(yaw_yaw) + abs(yaw_slip), abs(slip_yaw) + abs(slip_slip))

    return max(bound(-model["a_max"]), bound(model["a_max"]))


def step(x, u, dt):
    """evoadapt's physics step (single_track::step): as many equal RK4 steps as the stiffness needs."""
    if abs(x[3]) + model["a_max"] * dt < 0.1:
        n = 1
    else:
        n = min(max(math.ceil(stiffness(x[3]) * dt / 2.5), 1), 64)
    h = dt / n
    for _ in range(n):
        x = [float(v) for v in rk4(x, u, h)]
    return x


# Closed loop from rest at the default 100-Hz physics rate (several Runge-Kutta steps per physics step
# just above 0.1 m/s): the steering servo follows a sinusoid, the drive a speed of 5 m/s.
DT = 0.01
state = [0.0] * 7
trajectory = []
for n in range(2000):
    t = n * DT
    u = [6.0 * (0.25 * math.sin(0.8 * t) - state[2]), 1.5 * (5.0 - state[3])]
    state = step(state, u, DT)
    if (n + 1) % 100 == 0:
        trajectory.append(state)

print(
    json.dumps(
        {
            "source": "commonroad-vehicle-models 3.0.2, vehicle_dynamics_st",
            "model": model,
            "samples": samples,
            "closed_loop": {"dt": DT, "steps": 2000, "every": 100, "states": trajectory},
        },
        separators=(",", ":"),
    )
)
