"""Which arithmetic a model's autocast may use on the device at hand.

A config's ``bf16`` flag (APEX's ``ApexConfig.bf16``, DreamUp3D's ``TrainConfig.bf16``) asks for bf16 autocast;
:func:`bf16_autocast` says whether the device runs it natively, and only then is it turned on:

- CUDA: when the GPU supports bf16 (``torch.cuda.is_bf16_supported``).
- CPU: when oneDNN has bf16 kernels for it (``torch.ops.mkldnn._is_mkldnn_bf16_supported``: AVX-512 or newer)
  AND the CPU has bf16 instructions (AVX512-BF16 or AMX in /proc/cpuinfo's flags; on an Intel Xeon
  with AVX-512 but neither, oneDNN emulates bf16 and the APEX model step took 35-39 ms against 23-24 ms in fp32,
  benchmarks/results/apex_fps_xeon/).
  "Native" below means this check.
  On a CPU without them (measured on an AMD EPYC with AVX2 only, torch 2.13.0, one thread) bf16 autocast is
  emulated and about 9x slower than fp32: an APEX training step took 9.1 s against 0.97 s in fp32
  (benchmarks/apex_step_time.py), and the tracker ran at 3.3 frames per second against 31 on a machine
  where bf16 runs at full speed. There fp32 is used instead.

The environment variable ``WORKCELL_BF16`` overrides the check: ``auto`` (the default) as above, ``on`` honours
the request on any device (emulated bf16 where it is not native), ``off`` runs fp32 everywhere. The answer is
cached per device type: it depends on the machine and the environment at the first call, not on the call.
"""

from __future__ import annotations

import functools
import os

import torch

from workcell.errors import ConfigError

BF16_ENV = "WORKCELL_BF16"
BF16_MODES = ("auto", "on", "off")


@functools.cache
def bf16_mode() -> str:
    """``WORKCELL_BF16`` (module docstring): "auto", "on" or "off"; anything else raises ConfigError."""
    mode = os.environ.get(BF16_ENV, "auto").strip().lower() or "auto"
    if mode not in BF16_MODES:
        raise ConfigError(f"{BF16_ENV}={mode!r}: expected one of {', '.join(BF16_MODES)}")
    return mode


@functools.cache
def native_bf16(device_type: str) -> bool:
    """Whether ``device_type`` ("cpu", "cuda", ...) runs bf16 autocast natively (fast), as the module docstring says."""
    if device_type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if device_type == "cpu":
        try:
            kernels = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):  # a torch build without that query: keep fp32
            return False
        flags = cpu_flags()
        # oneDNN also says yes on AVX-512 without bf16 instructions, where it emulates them: slower than fp32
        # (an Intel Xeon with AVX-512 but no AVX512-BF16: the APEX model step 35-39 ms in bf16, 23-24 in fp32)
        return kernels and (flags is None or bool(flags & NATIVE_BF16_FLAGS))
    return False


def bf16_autocast(requested: bool, device_type: str) -> bool:
    """The ``enabled`` argument of ``torch.autocast(device_type, dtype=torch.bfloat16, ...)``: the config's
    request, where the device runs bf16 natively (or as ``WORKCELL_BF16`` says)."""
    mode = bf16_mode()
    return bool(requested) and mode != "off" and (mode == "on" or native_bf16(device_type))


def autocast(requested: bool, device_type: str) -> torch.autocast:
    """``torch.autocast(device_type, dtype=torch.bfloat16)``, enabled as :func:`bf16_autocast` says: the one
    place the models open their bf16 regions."""
    return torch.autocast(device_type, dtype=torch.bfloat16, enabled=bf16_autocast(requested, device_type))


NATIVE_BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})  # /proc/cpuinfo flags of CPUs with bf16 instructions


def _cpuinfo(field: str) -> str | None:
    """The value of the first ``field`` line of /proc/cpuinfo, or None where the file or the field is missing."""
    from pathlib import Path

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(field):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


@functools.cache
def cpu_flags() -> frozenset[str] | None:
    """The CPU's feature flags from /proc/cpuinfo, or None where that file is missing (then oneDNN's answer alone
    decides :func:`native_bf16`)."""
    flags = _cpuinfo("flags")
    return None if flags is None else frozenset(flags.split())


@functools.cache
def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ("AMD EPYC", "Intel(R) Xeon(R) ..."), or the platform's processor
    string where that file is missing; benchmarks write it beside their figures, since bf16 support differs."""
    import platform

    return _cpuinfo("model name") or platform.processor() or platform.machine()
