"""What the machine a run uses can do: its CPU, and the precision ``model.precision:
auto`` picks on it.

``auto`` picks bf16 where bf16 matmuls run in hardware: CUDA devices that support it,
and CPUs whose flags name a bf16 dot product (``avx512_bf16``, AVX-512 BF16) or bf16
tiles (``amx_bf16``, AMX). The choice follows the instructions the CPU reports, never
its vendor, and a run records it in ``versions.json``.
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path

BF16_FLAGS = ("avx512_bf16", "amx_bf16")  # /proc/cpuinfo flags of bf16 matmul hardware


@functools.cache
def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo (empty where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            break
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    return fields


def cpu_name() -> str:
    return _cpuinfo().get("model name") or platform.processor() or platform.machine()


def cpu_bf16_flags() -> list[str]:
    """The bf16 matmul flags this CPU reports (of ``BF16_FLAGS``)."""
    flags = set(_cpuinfo().get("flags", "").split())
    return [f for f in BF16_FLAGS if f in flags]


def resolve_precision(name: str, device_type: str) -> str:
    """``model.precision`` on a device of ``device_type``: 'auto' -> 'bf16' where bf16
    matmuls run in hardware (see the module), else 'fp32'; other names unchanged."""
    if name != "auto":
        return name
    if device_type == "cuda":
        import torch

        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if cpu_bf16_flags() else "fp32"


def describe(precision: str, device_type: str) -> dict[str, object]:
    """What ``versions.json`` records of the host and the model's precision."""
    return {
        "cpu": cpu_name(),
        "cpu_bf16_flags": cpu_bf16_flags(),
        "device": device_type,
        "precision": resolve_precision(precision, device_type),
        "precision_setting": precision,
    }
