"""Animation throughput and quality (issue 5).

Prints, for the reference skeleton on one core:
- baking speed in frames per second, for a whole gait (schedule, body, IK of all four
  legs, local rotations, Clip) and for the per-frame pose stage alone (FK + four leg
  IK solves + rotation conversion); the goal is ≥ 5,000 frames/s;
- IK solve time per leg, batched (per frame) and as one call for one target;
- per gait at 3 speeds from its Froude range, on flat and on uneven ground: foot
  skating per frame at 60 fps (as a fraction of hip height; goal ≤ 0.0005, a dog's
  mocap sits near 0.0014), duty factor and phase offset errors against the requested
  ones (goal ≤ 0.03), deepest paw below the ground (fraction of leg length; goal
  ≤ 0.005), worst IK residual (units) and RMS jerk.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from quadrig import reference_skeleton  # noqa: E402
from quadrig.anim.gait import GAITS, gait_speeds, generate_gait, hip_height  # noqa: E402
from quadrig.anim.metrics import motion_metrics  # noqa: E402
from quadrig.anim.pose import (  # noqa: E402
    LegPoser, forward_kinematics, local_from_world, matrices_to_quats, rest_local_matrices,
)
from quadrig.anim.terrain import Terrain  # noqa: E402
from quadrig.ik import leg_chains, solve_leg  # noqa: E402

UNEVEN = Terrain(lambda x, z: 0.03 * np.sin(2.1 * x + 0.3) * np.cos(1.7 * z) + 0.02 * np.sin(3.3 * z), "uneven")


def best(fn, repeat=5):
    t_best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        t_best = min(t_best, time.perf_counter() - t)
    return t_best


def main() -> None:
    sk = reference_skeleton()
    h = hip_height(sk)

    # -- baking throughput ---------------------------------------------------------------
    print("Baking (reference skeleton, 4 legs solved by IK every frame, one core)")
    for gait, seconds in (("trot", 10.0), ("rotary_gallop", 10.0), ("walk", 60.0)):
        v = float(gait_speeds(sk, gait)[1])
        res = generate_gait(sk, gait, v, seconds)
        n = res.times.size
        t = best(lambda: generate_gait(sk, gait, v, seconds), repeat=3)
        print(f"  generate_gait {gait:<14s} {seconds:4.0f} s @ 60 fps: {n:6d} frames in {t * 1e3:7.1f} ms "
              f"= {n / t:9.0f} frames/s")
    poser = LegPoser(sk)
    T = 6000
    R_loc = rest_local_matrices(sk, T)
    t_loc = np.broadcast_to(sk.translations, (T,) + sk.translations.shape).copy()
    t_loc[:, 0, 2] = np.linspace(0, 5, T)
    rng = np.random.default_rng(0)
    P0 = sk.world_positions()
    paws = np.stack([P0[c.joints[3]] for c in poser.chains])
    targets = paws + np.array([0.0, 0.0, 1.0]) * t_loc[:, 0, 2, None, None] + rng.uniform(-0.05, 0.05, (T, 4, 3))
    targets[..., 1] = np.abs(targets[..., 1])

    def stage():
        R_w, P_w = forward_kinematics(sk, R_loc, t_loc)
        poser.pose(R_w, P_w, targets)
        matrices_to_quats(local_from_world(sk, R_w))

    t = best(stage)
    print(f"  pose stage alone (FK + 4 leg IK + local quaternions), {T} frames: {t * 1e3:.1f} ms "
          f"= {T / t:.0f} frames/s")

    # -- IK per leg ---------------------------------------------------------------------
    print("\nIK solve time per leg (three-segment leg keeping phi)")
    for ch in leg_chains(sk):
        r = P0[ch.joints[0]]
        tg = P0[ch.joints[3]] + rng.uniform(-0.08, 0.08, (T, 3)) * [0.2, 0.5, 1.0]
        tb = best(lambda: solve_leg(ch, np.broadcast_to(r, (T, 3)), tg))
        one = best(lambda: [solve_leg(ch, r, tg[k]) for k in range(500)], repeat=3) / 500
        print(f"  {ch.key}: batched {tb / T * 1e6:6.2f} us/solve   single call {one * 1e6:6.1f} us/solve")

    # -- quality per gait ---------------------------------------------------------------
    print(f"\nQuality per gait at 3 speeds, 4 s at 60 fps (hip height {h:.3f} m)")
    head = (f"  {'gait':<18s} {'ground':<7s} {'v m/s':>6s} {'Fr':>5s} {'skate/h':>9s} {'d duty':>7s} "
            f"{'d phase':>7s} {'pen/leg':>8s} {'IK res':>8s} {'jerk':>8s}")
    print(head)
    worst = {"skate": 0.0, "duty": 0.0, "phase": 0.0, "pen": 0.0}
    for gait in GAITS:
        for ground, terrain in (("flat", None), ("uneven", UNEVEN)):
            skates = []
            for v in gait_speeds(sk, gait):
                res = generate_gait(sk, gait, float(v), 4.0, terrain=terrain)
                m = motion_metrics(res.clip, sk, terrain, paw_targets=res.paw_targets)
                dd = float(np.abs(m.duty - res.duty.mean(axis=0)).max())  # per leg: hind and fore differ
                dp = float(np.abs((m.phase_offset - res.offsets[0] + 0.5) % 1.0 - 0.5).max())
                skates.append(m.foot_skating_hip)
                worst["duty"] = max(worst["duty"], dd)
                worst["phase"] = max(worst["phase"], dp)
                worst["pen"] = max(worst["pen"], m.penetration_leg)
                print(f"  {gait:<18s} {ground:<7s} {v:6.2f} {res.params.froude:5.2f} {m.foot_skating_hip:9.6f} "
                      f"{dd:7.4f} {dp:7.4f} {m.penetration_leg:8.5f} {m.residual:8.1e} {m.jerk:8.0f}")
            print(f"  {gait:<18s} {ground:<7s} {'mean':>6s} {'':>5s} {np.mean(skates):9.6f}")
            worst["skate"] = max(worst["skate"], float(np.mean(skates)))
    print("\nAcceptance (worst over gaits):")
    print(f"  foot skating, mean over 3 speeds: {worst['skate']:.6f} x hip height (goal <= 0.0005)")
    print(f"  duty factor error {worst['duty']:.4f}, phase offset error {worst['phase']:.4f} (goal <= 0.03)")
    print(f"  deepest paw below ground: {worst['pen']:.6f} x leg length (goal <= 0.005)")


if __name__ == "__main__":
    main()
