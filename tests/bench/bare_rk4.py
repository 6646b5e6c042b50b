"""The baseline of ``cpf simulate``'s speed target: a bare pure-Python RK4 loop doing the mission's
plant work (3 vehicles x 40,000 RK4 steps of the same 6-DOF Sirene model, the plant kernel's own
Python source run by the interpreter on floats and lists), nothing else: no laws, no I/O.

Run as a process (``python -m tests.bench.bare_rk4``), start to exit, beside ``cpf simulate``.
"""

from __future__ import annotations

import math
import sys

VEHICLES, STEPS, DT_S = 3, 40_000, 0.01


def main(vehicles: int = VEHICLES, steps: int = STEPS) -> list[list[float]]:
    from cpf.vehicle import load_vehicle_file
    from sim_backend.kernel import _rhs, kernel_args

    rhs = _rhs.py_func                       # the model, interpreted
    M, J, Dl, Dq, Dwl, Dwq, rB, W, B, _ = kernel_args(load_vehicle_file())
    M, J, Dl, Dq, Dwl, Dwq, rB = (a.tolist() for a in (M, J, Dl, Dq, Dwl, Dwq, rB))
    u0, u1, u2 = 300.0, 10.0, -10.0
    h, hh, h6 = DT_S, 0.5 * DT_S, DT_S / 6.0
    fleet = []
    for i in range(vehicles):
        x = [0.0, 5.0 * i, 0.0, 1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
        k1, k2, k3, k4 = ([0.0] * 13 for _ in range(4))
        for _ in range(steps):
            rhs(x, u0, u1, u2, M, J, Dl, Dq, Dwl, Dwq, rB, W, B, k1)
            rhs([a + hh * b for a, b in zip(x, k1)], u0, u1, u2, M, J, Dl, Dq, Dwl, Dwq, rB, W, B, k2)
            rhs([a + hh * b for a, b in zip(x, k2)], u0, u1, u2, M, J, Dl, Dq, Dwl, Dwq, rB, W, B, k3)
            rhs([a + h * b for a, b in zip(x, k3)], u0, u1, u2, M, J, Dl, Dq, Dwl, Dwq, rB, W, B, k4)
            x = [a + h6 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
            qn = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
            x[3:7] = [q / qn for q in x[3:7]]
        fleet.append(x)
    return fleet


if __name__ == "__main__":
    final = main()
    print(f"bare RK4: {VEHICLES} x {STEPS} steps, final p = "
          f"{[round(v, 3) for v in final[0][:3]]}", file=sys.stderr)
