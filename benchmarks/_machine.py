"""What every benchmark records beside its numbers: CPU, cores, commit; and a best-of timer."""
from __future__ import annotations

import os
import platform
import subprocess
import time
from typing import Any, Callable


def best_time(f: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """(shortest wall time of ``repeat`` calls [s], the last call's result)."""
    ts, out = [], None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip() or None
    except OSError:
        return None


def machine() -> dict[str, Any]:
    return {"cpu": cpu_name(), "cores": os.cpu_count(), "commit": git_commit(),
            "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}


def equal_torque_params(tau: float, integrator: Any) -> Any:
    """SimulationParams of the default swimmer with both motors at the constant torque ``tau``
    [g µm² s⁻²] (τ < 0 push, τ > 0 pull) and the given IntegratorParams: the setting most
    integrator benchmarks start from."""
    from ibsolver.params import SimulationParams, SwimmerParams
    from ibsolver.structures.motor import TorqueSchedule
    motors = (TorqueSchedule.constant(tau),) * 2
    return SimulationParams(swimmer=SwimmerParams(motors=motors), integrator=integrator)
