"""Speed of the catheter models: prints one JSON object with ``--json``.

Figures are medians over repeats (these machines are shared and noisy); targets from the
models issue are included so a reader can compare in one place:

* ``force_from_angle_batch_per_s`` — PRB 3R sensorless inverse on a batch of 10^5 (≥ 1e5/s)
* ``force_from_angle_scalar_us`` — one scalar call (≤ 500 µs)
* ``prb_forward_scalar_us`` — one scalar PRB forward solve (≤ 100 µs)
* ``beam_forward_us`` — one exact-elastica forward solve (≤ 1000 µs)
* ``beam_inverse_us``, ``fem_solve_ms``, ``prb_forward_batch_per_s`` — for information

Usage: python bench/models.py [--json] [--repeats N]
"""
from __future__ import annotations

import argparse
import math
import sys

import _bench  # first: import path (bench/sim.py must not shadow the sim package)
import numpy as np

from shared.calibration import default_calibration
from shared.models import beam, fem
from shared.units import GF

L, EI, TIP = 0.065, 5.9e-4, 0.015


def measure(repeats: int = 5) -> dict:
    model = default_calibration().model
    rng = np.random.default_rng(0)
    n_batch = 100_000
    phi_free = rng.uniform(math.radians(30), math.radians(110), n_batch)
    force = rng.uniform(5, 40, n_batch) * GF
    direction = phi_free - math.pi / 2
    mz = model.actuation_moment(phi_free)
    print("bench/models: building a batch of poses", file=sys.stderr)
    phi = model.forward(force * np.cos(direction), force * np.sin(direction), mz)[:, 2]

    print("bench/models: force_from_angle batch", file=sys.stderr)
    batch_s = _bench.median_per_call(lambda: model.force_from_angle(phi, mz, direction), 1, repeats)
    fwd_batch_s = _bench.median_per_call(lambda: model.forward(force * np.cos(direction), force * np.sin(direction), mz), 1, repeats)
    p0, m0, d0 = float(phi[0]), float(mz[0]), float(direction[0])
    f0 = float(force[0])
    fx0, fy0 = f0 * math.cos(d0), f0 * math.sin(d0)
    print("bench/models: scalar calls", file=sys.stderr)
    ffa_s = _bench.median_per_call(lambda: model.force_from_angle(p0, m0, d0), 2000, repeats)
    fwd_s = _bench.median_per_call(lambda: model.forward(fx0, fy0, m0), 2000, repeats)
    mz_beam = beam.moment_for_angle(math.radians(80), L, EI)
    print("bench/models: beam and FEM", file=sys.stderr)
    beam_s = _bench.median_per_call(lambda: beam.tip_pose(L, EI, 0.0, -0.2, mz_beam, rigid_tip=TIP), 100, repeats)
    beam_phi = float(beam.tip_pose(L, EI, 0.0, -0.2, mz_beam, rigid_tip=TIP)[2])
    beam_inv_s = _bench.median_per_call(lambda: beam.force_from_angle(beam_phi, L, EI, -math.pi / 2, mz=mz_beam, rigid_tip=TIP),
                           30, repeats)
    fem_s = _bench.median_per_call(lambda: fem.tip_pose(L, EI, 0.0, -0.2, mz_beam, n_elements=20, load_steps=20), 3, repeats)
    return {
        "force_from_angle_batch_n": n_batch,
        "force_from_angle_batch_per_s": n_batch / batch_s,
        "force_from_angle_batch_target_per_s": 1e5,
        "force_from_angle_scalar_us": ffa_s * 1e6,
        "force_from_angle_scalar_target_us": 500.0,
        "prb_forward_scalar_us": fwd_s * 1e6,
        "prb_forward_scalar_target_us": 100.0,
        "prb_forward_batch_per_s": n_batch / fwd_batch_s,
        "beam_forward_us": beam_s * 1e6,
        "beam_forward_target_us": 1000.0,
        "beam_inverse_us": beam_inv_s * 1e6,
        "fem_solve_ms": fem_s * 1e3,
        "fem_elements": 20,
        "fem_load_steps": 20,
        "repeats": repeats,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (median)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        print("error: --repeats must be >= 1", file=sys.stderr)
        return 2
    _bench.emit(measure(args.repeats), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
