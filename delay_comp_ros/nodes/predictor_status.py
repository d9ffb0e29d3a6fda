"""What the predictor node reports: its status rows, its diagnostics and its stop summary."""

from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from delay_comp_ros.conventions import status_labels
from delay_comp_ros.core.types import FloatArray, step_of_ns
from delay_comp_ros.nodes.cdr import ArrayWriter
from delay_comp_ros.nodes.listened import ListenedPublisher
from delay_comp_ros.nodes.predictor_params import ODOM_FAULTS, TIMER_FAULTS
from delay_comp_ros.nodes.summary import write_summary


class StatusRows:
    """``predictor/status`` rows (``t, compute_ms, e_1..e_m, fault_flags``) and the compute times
    ``/diagnostics`` reports. With ``status_period`` > 1 a row is published on the steps k that
    are its multiples: the largest e_i since the previous row and the union of its flags. A row
    is built and published only while a subscription is matched (the compute times always)."""

    def __init__(self, pub: ListenedPublisher, m: int, dt_ns: int, status_period: int) -> None:
        self.pub, self.dt_ns, self.status_period = pub, dt_ns, status_period
        msg = Float64MultiArray()
        labels = status_labels(m)
        msg.layout.dim = [
            MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))
        ]
        self.writer = ArrayWriter(msg, len(labels))
        self.values = [0.0] * len(labels)  # the row's numbers, reused
        self.row_errors = np.full(m, np.nan)  # status_period > 1: largest e_i since the last row
        self.row_flags = 0
        self.reset()

    def reset(self) -> None:
        """No compute time measured since the last diagnostics."""
        self.compute_sum, self.compute_max, self.compute_n = 0.0, 0.0, 0

    def row(self, ns: int, flags: int, start: float, errors: FloatArray) -> None:
        """The step stamped ns, begun at perf_counter() = start, with its flags and e_i."""
        compute_ms = (time.perf_counter() - start) * 1e3
        self.compute_sum += compute_ms
        self.compute_n += 1
        self.compute_max = max(self.compute_max, compute_ms)
        if self.status_period > 1:
            np.fmax(self.row_errors, errors, out=self.row_errors)
            self.row_flags |= flags
            if step_of_ns(ns, self.dt_ns) % self.status_period:
                return
            errors, flags = self.row_errors, self.row_flags
            self.row_flags = 0
        if self.pub.listened:  # else nobody would receive the row: not built
            values = self.values
            values[0], values[1], values[-1] = ns * 1e-9, compute_ms, float(flags)
            values[2:-1] = errors.tolist()
            self.pub.publish(self.writer.write(values))
        else:
            self.pub.skipped()
        if self.status_period > 1:
            self.row_errors.fill(np.nan)

    def diagnostics(
        self,
        hardware_id: str,
        predictor_name: str,
        counters: dict[str, int],
        timed_out: bool,
        extra: dict[str, object],
        errors: FloatArray,
        max_error: FloatArray,
    ) -> DiagnosticArray:
        """The periodic ``predictor_node: predictor`` status (compute times since the last one;
        ``extra``: the supervisor's values); the header stamp is left to the caller."""
        c = counters
        faults = sum(c.get(f"odom_{f}", 0) for f in ODOM_FAULTS + TIMER_FAULTS)
        faults += c["timeouts"] + c["nonfinite_cmd"] + c.get("clock_jumps", 0)
        status = DiagnosticStatus(name="predictor_node: predictor", hardware_id=hardware_id)
        status.level = DiagnosticStatus.OK if faults == 0 else DiagnosticStatus.WARN
        if timed_out:
            status.level = DiagnosticStatus.ERROR
        status.message = (
            f"{predictor_name}: {c['steps']} steps"
            + (f", {faults} faults" if faults else "")
            + (", odometry timed out" if timed_out else "")
        )
        mean = self.compute_sum / max(self.compute_n, 1)
        values: dict[str, object] = {
            "predictor": predictor_name,
            **extra,
            **c,
            "compute_ms_mean": f"{mean:.4f}",
            "compute_ms_max": f"{self.compute_max:.4f}",
        }
        for i in range(len(errors)):
            values[f"e_{i + 1}"] = f"{errors[i]:.3e}"
            values[f"e_{i + 1}_max"] = f"{max_error[i]:.3e}"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self.reset()
        return DiagnosticArray(status=[status])


def report_stop(
    summary_file: str, name: str, counters: dict[str, int], max_error: FloatArray, reference: str
) -> None:
    """The summary file (state ``stopped``) and the one line on stderr when the node stops."""
    c = counters
    write_summary(
        summary_file,
        {
            "node": name,
            "state": "stopped",
            "steps": c["steps"],
            "counters": dict(c),
            "max_prediction_error": max_error.tolist(),
            "reference": reference,
        },
    )
    print(
        f"predictor_node stopped: {c['steps']} steps, cpu {time.process_time():.3f} s, "
        f"max e = {max_error.tolist()}, counters {c}",
        file=sys.stderr,
        flush=True,
    )
