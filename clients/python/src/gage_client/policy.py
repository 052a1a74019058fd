"""A trained policy module run locally with wasmtime, bit-identical to the server's `act`.

The module is self-contained WebAssembly (ABI version 1): it imports nothing and exports
its `memory` and eight functions:

    abi_version() -> i32            1
    obs_dim(), action_dim() -> i32  the sizes of the two arrays
    obs_ptr(), action_ptr() -> i32  where they sit in `memory` (f32, little-endian)
    seed(i64)                       restarts the sampler: the same seed, the same samples
    set_goal_achievement(f32)       moves the sampling floor to goal achievement g
    act(mode i32) -> i32            0 deterministic, 1 GAGE sampling; returns 0, or -1 for
                                    an unknown mode, -2 for a NaN or infinite observation

A host writes a raw observation at `obs_ptr` (the module normalizes it), calls `act`,
and reads the action, in the task's units, at `action_ptr`. A custom section named
`gage.policy` holds JSON metadata: task, algorithm, action space, the job spec,
observation and action names and bounds, and the floor at export.

Why the bits match the server's: WebAssembly arithmetic is defined to the bit (the
module uses no relaxed SIMD); `act_batch` makes the calls the server makes for
`POST /v1/jobs/{id}/act` (a fresh instance, `seed(seed)`, `set_goal_achievement(g)` when
given, then `act` per row in order); and both see the same f32 inputs. That last part
needs care: the module takes f32, and a Python float is an f64. Here each value is
rounded to the nearest f32 (`to_f32`, ties to even). The server reads the JSON number
straight to f32, which is the same except where the f64 lies exactly halfway between two
f32s and its shortest decimal does not, so `Job.act` sends values already rounded by
`to_f32` (whose decimals read back as exactly those f32s), and reads the actions back
with `f32_from_decimal`, the server's rounding. Actions are f32 values, held as the
Python floats equal to them.

The instance runs under the server's sandbox limits (100 M units of fuel per call, 64 MiB
of memory), so a module that loops or grows without bound traps (`wasmtime.Trap`)
instead of hanging.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import wasmtime

ABI_VERSION = 1
METADATA_SECTION = "gage.policy"
MODES = {"deterministic": 0, "stochastic": 1}
FUEL_PER_CALL = 100_000_000
MAX_MEMORY_BYTES = 64 << 20
_ACT_ERRORS = {-1: "unknown mode", -2: "an observation is NaN or infinite"}
_EXPORTS = (
    "abi_version",
    "obs_dim",
    "action_dim",
    "obs_ptr",
    "action_ptr",
    "seed",
    "set_goal_achievement",
    "act",
)


class Policy:
    """A policy module, compiled once; `act` runs it on one persistent instance."""

    def __init__(self, wasm: bytes) -> None:
        self.wasm = bytes(wasm)
        self.sha256 = hashlib.sha256(self.wasm).hexdigest()
        self.metadata: dict[str, Any] = json.loads(custom_section(self.wasm, METADATA_SECTION))
        config = wasmtime.Config()
        config.consume_fuel = True
        self._engine = wasmtime.Engine(config)
        self._module = wasmtime.Module(self._engine, self.wasm)
        if self._module.imports:
            names = [f"{i.module}.{i.name}" for i in self._module.imports]
            raise ValueError(f"a policy module imports nothing; this one imports {names}")
        exported = {e.name for e in self._module.exports}
        missing = [n for n in ("memory",) + _EXPORTS if n not in exported]
        if missing:
            raise ValueError(f"the module lacks the ABI exports {missing}")
        self._instance = _Instance(self._engine, self._module)
        self.obs_dim = self._instance.obs_dim
        self.action_dim = self._instance.action_dim

    @classmethod
    def from_file(cls, path: str | Path) -> Policy:
        return cls(Path(path).read_bytes())

    def save(self, path: str | Path) -> None:
        Path(path).write_bytes(self.wasm)

    @property
    def task(self) -> str:
        return str(self.metadata["task"])

    @property
    def algorithm(self) -> str:
        return str(self.metadata["algorithm"])

    def act(self, obs: Sequence[float], mode: str = "deterministic") -> list[float]:
        """The action for one raw observation, in the task's units.

        `deterministic`: the Gaussian mean (`tanh` of it for SAC), or the most probable
        bin of a discrete policy. `stochastic`: GAGE sampling at the current floor, from
        the instance's sampler, which goes on from call to call until `seed` restarts it.
        """
        return self._instance.act(obs, mode)

    def seed(self, seed: int) -> None:
        """Restarts the sampler of the persistent instance (0 <= seed < 2**64)."""
        self._instance.seed(seed)

    def set_goal_achievement(self, g: float) -> None:
        """Moves the persistent instance's sampling floor to goal achievement `g` in [0, 1]."""
        self._instance.set_goal_achievement(g)

    def reset(self) -> None:
        """A fresh persistent instance: the floor at export, the sampler as instantiated."""
        self._instance = _Instance(self._engine, self._module)

    def act_batch(
        self,
        observations: Sequence[Sequence[float]],
        mode: str = "deterministic",
        seed: int = 0,
        goal_achievement: float | None = None,
    ) -> list[list[float]]:
        """Actions for a batch, as `POST /v1/jobs/{id}/act` computes them for the same
        arguments: on a fresh instance (the persistent one is left as it was), seeded with
        `seed`, its floor moved to `goal_achievement` when given, one row after another."""
        instance = _Instance(self._engine, self._module)
        instance.seed(seed)
        if goal_achievement is not None:
            instance.set_goal_achievement(goal_achievement)
        return [instance.act(obs, mode) for obs in observations]


class _Instance:
    """One instance of the module in its own store, with the ABI's exports at hand."""

    def __init__(self, engine: wasmtime.Engine, module: wasmtime.Module) -> None:
        self._store = wasmtime.Store(engine)
        self._store.set_limits(memory_size=MAX_MEMORY_BYTES)
        self._store.set_fuel(FUEL_PER_CALL)
        instance = wasmtime.Instance(self._store, module, [])
        exports = instance.exports(self._store)
        self._memory: wasmtime.Memory = exports["memory"]
        self._f = {name: exports[name] for name in _EXPORTS}
        abi = self._call("abi_version")
        if abi != ABI_VERSION:
            raise ValueError(f"the module has ABI version {abi}; this client runs version {ABI_VERSION}")
        self.obs_dim = int(self._call("obs_dim"))
        self.action_dim = int(self._call("action_dim"))
        self._obs_ptr = int(self._call("obs_ptr"))
        self._action_ptr = int(self._call("action_ptr"))

    def _call(self, name: str, *args: Any) -> Any:
        self._store.set_fuel(FUEL_PER_CALL)
        return self._f[name](self._store, *args)

    def seed(self, seed: int) -> None:
        if not 0 <= seed < 1 << 64:
            raise ValueError(f"seed {seed} is not in [0, 2**64)")
        # The ABI takes an i64; the server passes its u64 seed bit for bit.
        self._call("seed", seed - (1 << 64) if seed >= 1 << 63 else seed)

    def set_goal_achievement(self, g: float) -> None:
        self._call("set_goal_achievement", to_f32(g))

    def act(self, obs: Sequence[float], mode: str) -> list[float]:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {sorted(MODES)}")
        if len(obs) != self.obs_dim:
            raise ValueError(f"the observation holds {len(obs)} values; the policy takes {self.obs_dim}")
        self._memory.write(self._store, _f32_bytes(obs), self._obs_ptr)
        code = self._call("act", MODES[mode])
        if code != 0:
            raise ValueError(f"act returned {code}: {_ACT_ERRORS.get(code, 'unknown error')}")
        raw = self._memory.read(self._store, self._action_ptr, self._action_ptr + 4 * self.action_dim)
        return list(struct.unpack(f"<{self.action_dim}f", bytes(raw)))


def to_f32(value: float) -> float:
    """The f32 nearest to `value` (ties to even; infinity past the largest f32), as the
    Python float equal to it: what the module sees of `value`."""
    return struct.unpack("<f", _f32_one(float(value)))[0]


# Halfway between the largest f32 and the next power of two: the decimals at or above it
# (ties to even) read as infinity.
_F32_OVERFLOW = float.fromhex("0x1.ffffffp+127")


def f32_from_decimal(text: str) -> float:
    """The f32 nearest to the decimal number `text` (ties to even), as a Python float: what
    a parser that reads decimals straight to f32 gives, as the server's does.

    Reading `text` as an f64 first and rounding that to f32 agrees, except where the f64
    is exactly halfway between two f32s while `text` is not: there the decimal's own side
    of the halfway point decides, compared exactly.
    """
    x = float(text)
    a = to_f32(x)
    if a == x or math.isnan(x) or math.isinf(x):
        return a
    lo, hi = (a, _f32_step(a, up=True)) if a < x else (_f32_step(a, up=False), a)
    if math.isinf(hi):
        mid = _F32_OVERFLOW
    elif math.isinf(lo):
        mid = -_F32_OVERFLOW
    else:
        mid = (lo + hi) / 2  # exact: two neighbouring f32s have 25 bits between them
    if x != mid:
        return a
    exact = Fraction(text)
    if exact == Fraction(mid):
        return a
    return hi if exact > Fraction(mid) else lo


def _f32_step(a: float, up: bool) -> float:
    """The f32 next to the f32 `a`, above it (`up`) or below it."""
    if a == 0:
        bits = 0x00000001 if up else 0x80000001
    else:
        (bits,) = struct.unpack("<I", struct.pack("<f", a))
        bits += 1 if (a > 0) == up else -1
    return struct.unpack("<f", struct.pack("<I", bits))[0]


def _f32_bytes(values: Sequence[float]) -> bytes:
    """Little-endian f32s, each rounded from the value as Rust's `as f32` rounds: to
    nearest, and past the largest f32 to infinity (where `struct` refuses)."""
    try:
        return struct.pack(f"<{len(values)}f", *values)
    except OverflowError:
        return b"".join(_f32_one(float(v)) for v in values)


def _f32_one(v: float) -> bytes:
    try:
        return struct.pack("<f", v)
    except OverflowError:
        return struct.pack("<f", math.copysign(math.inf, v))


def custom_section(wasm: bytes, name: str) -> bytes:
    """The contents of the module's first custom section called `name` (ValueError when
    it has none). The binary format: the magic and version, then sections, each an id
    byte and a LEB128 size; a custom section (id 0) starts with its name."""
    if wasm[:4] != b"\0asm":
        raise ValueError("not a WebAssembly module")
    pos = 8
    while pos < len(wasm):
        section_id = wasm[pos]
        size, pos = _leb128(wasm, pos + 1)
        end = pos + size
        if section_id == 0:
            length, start = _leb128(wasm, pos)
            if wasm[start : start + length].decode("utf-8", "replace") == name:
                return wasm[start + length : end]
        pos = end
    raise ValueError(f"the module has no {name!r} section")


def _leb128(data: bytes, pos: int) -> tuple[int, int]:
    """An unsigned LEB128 number at `pos`, and the position after it."""
    value = shift = 0
    while True:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
