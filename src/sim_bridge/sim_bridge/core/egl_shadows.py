"""Switch off the shadow map of pybullet's EGL renderer plugin (no rclpy here).

The plugin draws every frame through ``GLInstancingRenderer::renderScene``, which, while
the plugin's global ``bool useShadowMap`` is true (its default; no pybullet call reaches
it in DIRECT mode, and ``getCameraImage(shadow=0)`` is for the tiny renderer only),
first clears and draws a 4096x4096 depth-only shadow map from the light, then the scene
with the shadow shader. On Mesa's llvmpipe that shadow pass is about half of a 640x480
frame (docs/sim_bridge.md: 52 ms instead of 88-100 ms of CPU), whatever the image size,
and it adds a wrong dark band across the far half of the table (the light's frustum clips
at 1 m from the light). With the flag false the plugin takes its plain path
(``renderSceneInternal(B3_DEFAULT_RENDERMODE)``: same geometry and diffuse/specular
lighting, no cast shadows).

The flag is not exported, so this module finds it in the plugin's ELF symbol table (the
pybullet wheels ship it unstripped) and writes it in the loaded copy, found through
/proc/self/maps. Every step is checked (an ELF64 little-endian file, a one-byte data
symbol, a mapping of the file at offset 0, the byte reads 1 before it is written) and
anything unexpected leaves the plugin as it is and says why.
"""

from __future__ import annotations

import ctypes
import os
import struct
from functools import lru_cache

FLAG = "useShadowMap"
_SHT_SYMTAB = 2
_PT_LOAD = 1
_STT_OBJECT = 1


@lru_cache(maxsize=4)
def _symbol(path: str, name: str, mtime_ns: int) -> tuple[int, int] | None:
    """(st_value, st_size) of the data symbol ``name`` in the ELF64 file ``path``, or None."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:  # ELF, 64-bit, little endian
        return None
    phoff, shoff = struct.unpack_from("<QQ", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    loads = [struct.unpack_from("<IIQQ", data, phoff + i * phentsize) for i in range(phnum)]
    first_load = next((ph for ph in loads if ph[0] == _PT_LOAD), None)
    if first_load is None or first_load[2] != 0 or first_load[3] != 0:  # mapped at its load address + 0
        return None
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    key = name.encode()
    for _name, sh_type, _flags, _addr, offset, size, link, _info, _align, entsize in sections:
        if sh_type != _SHT_SYMTAB or entsize != 24:
            continue
        str_off = sections[link][4]
        for k in range(size // 24):
            st_name, st_info, _other, shndx, value, st_size = struct.unpack_from("<IBBHQQ", data, offset + 24 * k)
            if st_info & 0xF != _STT_OBJECT or shndx == 0:
                continue
            end = data.index(b"\0", str_off + st_name)
            if data[str_off + st_name:end] == key:
                return value, st_size
    return None


def _load_base(path: str) -> int | None:
    """Address where ``path`` is mapped at file offset 0 in this process, or None."""
    real = os.path.realpath(path)
    with open("/proc/self/maps") as fh:
        for line in fh:
            parts = line.split(maxsplit=5)
            if len(parts) == 6 and parts[5].strip() == real and int(parts[2], 16) == 0:
                return int(parts[0].split("-")[0], 16)
    return None


def set_shadow_map(plugin_path: str, enabled: bool) -> tuple[bool, str]:
    """Set the loaded EGL plugin's ``useShadowMap``. Returns (done, reason): done is True
    when the flag now has the asked value (also when it already had it)."""
    try:
        sym = _symbol(plugin_path, FLAG, os.stat(plugin_path).st_mtime_ns)
    except (OSError, struct.error, ValueError, IndexError) as exc:
        return False, f"cannot read the symbol table of {plugin_path}: {exc}"
    if sym is None:
        return False, f"no data symbol {FLAG!r} in {plugin_path} (stripped or another pybullet build)"
    value, size = sym
    if size != 1:
        return False, f"{FLAG} in {plugin_path} has size {size}, expected a one-byte bool"
    try:
        base = _load_base(plugin_path)
    except OSError as exc:
        return False, f"cannot read /proc/self/maps: {exc}"
    if base is None:
        return False, f"{plugin_path} is not loaded in this process"
    flag = ctypes.c_uint8.from_address(base + value)
    if flag.value not in (0, 1):
        return False, f"{FLAG} reads {flag.value}, not a bool: left alone"
    if flag.value == int(enabled):
        return True, "already " + ("on" if enabled else "off")
    flag.value = int(enabled)
    return True, "on" if enabled else "off"


def disable_shadow_map(plugin_path: str) -> tuple[bool, str]:
    """``set_shadow_map(plugin_path, False)``."""
    return set_shadow_map(plugin_path, False)
