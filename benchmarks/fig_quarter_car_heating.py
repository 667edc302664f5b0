"""The oil temperature of a self-heating damper (docs/models.md §10.3) in the quarter-car over a
long rough road: docs/figures/fig_p7_quarter_car_heating.png.

The reference damper (M7) with C_th = 1 kJ/K, hA_th = 15 W/K, T0 = T_amb = 20 °C in the default
truck corner on an ISO 8608 class C road at 20 m/s for 60 s. Run from the repository root:

    PYTHONPATH=$PWD python benchmarks/fig_quarter_car_heating.py [--t-end 60]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import jaxdamper as jd
from jaxdamper.vehicle.figures import heating_figure
from jaxdamper.vehicle.simulate import simulate_vehicle

HEAT = dict(C_th=1000.0, hA_th=15.0, T_amb=293.15, T0=293.15)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=60.0)
    ap.add_argument("--out", default="docs/figures/fig_p7_quarter_car_heating.png")
    a = ap.parse_args()
    p = jd.Params(**HEAT)
    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
    run = simulate_vehicle(params=p, road="iso8608:C:20", t_end=a.t_end, t_start=2.0,
                           n_save=int(a.t_end * 20) + 1, seed=0, max_steps=2_000_000)
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    assert run.status == 0, run.status
    heating_figure(a.out, run, p, title=f"reference damper, truck corner, ISO 8608 C road at "
                                        f"20 m/s, {a.t_end:g} s")
    info = dict(wall_s=time.perf_counter() - t0,
                cpu_s=(c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime),
                n_steps=run.n_steps, load=os.getloadavg()[0],
                **{k: run.metrics[k] for k in ("temperature_max", "temperature_end",
                                               "temperature_rise", "damper_power",
                                               "rms_body_acc_wk")})
    print(json.dumps(info, indent=1))


if __name__ == "__main__":
    main()
