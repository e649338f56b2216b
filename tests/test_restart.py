"""Exact restarts: save at step n, load, run m == run n + m straight through, bit for bit;
and a damaged file is refused with RestartError before any state is built.

Reference: the straight-through run itself (the restart contract in simulation.py and
io/restart.rs: "continuing from it is bit-identical to running straight through"). The file
layout (magic "SINTDEM\\0", u32 version, u64 payload length, u32 CRC-32, payload) is from
crates/sinterdem-core/src/io/restart.rs; the CRC is the IEEE CRC-32 that zlib.crc32 computes.
"""
import json
import os
import struct
import zlib

from pathlib import Path

import numpy as np
import pytest

import sinterdem as sd
from sinterdem import _core

PACK = str(Path(__file__).resolve().parent / "data" / "pack_1728.txt")  # copy of shared/bench
K1, K2, KC, PHI, MU = 1e4, 2e4, 2e3, 0.002, 0.5
MAT = dict(k1=K1, k2=K2, kc=KC, phi_f=PHI, k_s=2e3, mu_s=MU, gamma_t=1.0, k_r=1e3, mu_r=0.1, gamma_r=0.2,
           k_o=1e3, mu_o=0.1, gamma_o=0.2, gamma_n=5.0, density=1.0)
HEADER = 24
DROP = object()  # a metadata key left out


def load_pack():
    with open(PACK) as f:
        f.readline()
        L = float(f.readline().split()[1])
    d = np.loadtxt(PACK, skiprows=2)
    return d[:, :3], d[:, 3], L


def build(seed=7, threads=1):
    """The shared packing, periodic in x, y, between a bottom wall on a cosine ramp and a
    servo-controlled top wall; plastic, adhesive, frictional, rolling and torsion resistance,
    a small phi_f so many contacts reach the limit branch."""
    x, r, L = load_pack()
    mat = sd.Material(**MAT)
    zlo, zhi = (x[:, 2] - r).min(), (x[:, 2] + r).max()
    sim = sd.Simulation(box=((0, 0, zlo - 1), (L, L, zhi + 1)), dt=2e-4, periodic=(True, True, False),
                        seed=seed, threads=threads, skin=0.03)
    sim.add_species("grain", mat)
    rng = np.random.default_rng(seed)
    sim.add_particles(x, r, velocities=rng.normal(0, 0.3, x.shape))
    sim.angular_velocities = rng.normal(0, 0.3, x.shape)
    sim.add_wall((0, 0, 1), (0, 0, zlo + 0.01), mat, motion=sd.CosineRamp(amplitude=0.2, period=1.0), name="bottom")
    sim.add_wall((0, 0, -1), (0, 0, zhi - 0.01), mat,
                 motion=sd.Servo(target=60.0, gain=2e-3, max_speed=0.1, ramp_time=0.2), name="top")
    return sim


def branches(sim):
    """Counts of contacts on each branch of the law (spec "Normal force" and "Tangential")."""
    c, r = sim.contacts(), sim.radii
    ai = r[c["i"]]
    aj = r[np.where(c["is_wall"], 0, c["j"])]
    ds = np.where(c["is_wall"], 2 * ai, 2 * ai * aj / (ai + aj))
    lim = K2 / (K2 - K1) * PHI * ds
    d, dm, fh = c["overlap"], c["delta_max"], c["f_hys"]
    f_c = np.maximum(0.0, c["f_n"] + c["kc"] * d)
    return {
        "loading": int(((d == dm) & (dm < lim)).sum()),
        "limit": int(np.isclose(dm, lim, rtol=1e-12).sum()),
        "unloading": int(((d < dm) & (fh > 0)).sum()),
        "tensile": int((fh < 0).sum()),
        "adhesive_limit": int(((fh < 0) & np.isclose(fh, -c["kc"] * d, rtol=1e-9)).sum()),
        "sliding": int(((c["f_t"] > 0) & np.isclose(c["f_t"], MU * f_c, rtol=1e-9)).sum()),
        "wall": int(c["is_wall"].sum()),
    }


STATE = ("positions", "velocities", "angular_velocities", "forces", "torques", "radii", "masses", "ids", "species")


def assert_same(a, b):
    for name in STATE:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    ca, cb = a.contacts(), b.contacts()
    assert ca.keys() == cb.keys()
    for k in ca:
        assert np.array_equal(ca[k], cb[k]), f"contacts[{k!r}]"
    assert [w.name for w in a.walls] == [w.name for w in b.walls]
    for wa, wb in zip(a.walls, b.walls):
        assert np.array_equal(wa.point, wb.point), wa.name
        assert np.array_equal(wa.force, wb.force), wa.name
        assert (wa.offset, wa.speed, wa.work, wa.area) == (wb.offset, wb.speed, wb.work, wb.area), wa.name
        assert wa.motion == wb.motion
    assert (a.step, a.time, a.dt, a.growth_rate) == (b.step, b.time, b.dt, b.growth_rate)
    assert a._core.rebuilds == b._core.rebuilds and a._core.rng_state == b._core.rng_state
    assert np.array_equal(a.stress(), b.stress())
    assert a.energies() == b.energies()


@pytest.fixture(scope="module")
def straight():
    """n + m steps straight through, with the state at n kept as restart bytes."""
    sim = build()
    sim.prepare()
    sim.energies()  # fixes the ledger's zero in sim.meta, which the restart carries
    sim.run(700)
    at_n = sim._core.to_restart(sim._meta_bytes())
    br = branches(sim)
    bottom = sim.wall("bottom")
    mid_ramp = 0 < bottom.offset < 0.2 and bottom.speed > 0 and sim.wall("top").speed != 0  # servo working
    sim.run(800)
    return sim, at_n, br, mid_ramp


def test_state_at_save_has_every_branch(straight):
    _, _, br, mid_ramp = straight
    for k, v in br.items():
        assert v >= 5, (k, br)
    assert mid_ramp


def test_save_load_continue_is_bit_identical(straight, tmp_path):
    ref, _, _, _ = straight
    sim = build()
    sim.prepare()
    sim.energies()
    sim.run(700)
    path = tmp_path / "state.restart"
    sim.save(path)
    assert not os.path.exists(f"{path}.tmp")  # atomic: the temporary was renamed
    loaded = sd.Simulation.load(path)
    assert_same(loaded, sim)  # an exact copy of the state
    assert isinstance(loaded.wall("top").motion, sd.Servo)
    assert loaded.wall("bottom").motion == sd.CosineRamp(amplitude=0.2, period=1.0)
    assert loaded.species_names == ["grain"] and loaded.seed == 7
    loaded.run(800)
    assert_same(loaded, ref)


def test_restart_in_two_legs_and_with_threads(straight, tmp_path):
    ref, at_n, _, _ = straight
    p1 = tmp_path / "a.restart"
    p1.write_bytes(at_n)
    s1 = sd.Simulation.load(p1, threads=2)
    s1.run(300)
    p2 = tmp_path / "b.restart"
    s1.save(p2)
    s2 = sd.Simulation.load(p2)
    s2.run(500)
    assert_same(s2, ref)


def test_restart_keeps_healed_contacts(tmp_path):
    sim = build()
    sim.run(200)
    n = sim.heal(5e3, where="near_tensile_limit", fraction=0.5)
    assert n > 0
    sim.save(tmp_path / "h.restart")
    loaded = sd.Simulation.load(tmp_path / "h.restart")
    c = loaded.contacts()
    assert c["healed"].sum() == n and np.all(c["kc"][c["healed"]] == 5e3)
    sim.run(300)
    loaded.run(300)
    assert_same(loaded, sim)


def test_restart_of_an_unprepared_and_of_an_empty_simulation(tmp_path):
    sim = build()  # never run: no list, no forces yet
    sim.save(tmp_path / "u.restart")
    loaded = sd.Simulation.load(tmp_path / "u.restart")
    sim.run(50)
    loaded.run(50)
    assert_same(loaded, sim)
    e = sd.Simulation(box=((0, 0, 0), (5, 5, 5)), dt=1e-4, periodic=(True, False, True), seed=3)
    e.add_species("a", sd.Material(k1=1.0, k2=2.0))
    e.save(tmp_path / "e.restart")
    le = sd.Simulation.load(tmp_path / "e.restart")
    assert le.n == 0 and le.box[2] == (True, False, True) and le.pair_material("a", "a").k2 == 2.0


# ----------------------------------------------------------------------------- damaged files


@pytest.fixture(scope="module")
def small_bytes():
    """A small state with walls and contacts: restart bytes and the simulation."""
    x, r, _ = load_pack()
    keep = (x[:, 0] < 3.5) & (x[:, 1] < 3.5) & (x[:, 2] < 3.5)
    mat = sd.Material(**MAT)
    sim = sd.Simulation(box=((-1, -1, -1), (4.5, 4.5, 4.5)), dt=2e-4, periodic=(False, False, False), seed=1)
    sim.add_species("grain", mat)
    sim.add_particles(x[keep], r[keep], velocities=np.random.default_rng(1).normal(0, 0.1, (keep.sum(), 3)))
    lo, hi = (x[keep] - r[keep, None]).min(0), (x[keep] + r[keep, None]).max(0)
    for k in range(3):
        nrm = np.eye(3)[k]
        sim.add_wall(nrm, nrm * (lo[k] + 0.005), mat)
        sim.add_wall(-nrm, nrm * (hi[k] + 0.01), mat)
    sim.run(100)
    assert len(sim.contacts()["i"]) > 10
    return sim._core.to_restart(sim._meta_bytes())


def refuses(tmp_path, data, *words):
    p = tmp_path / "bad.restart"
    p.write_bytes(bytes(data))
    with pytest.raises(sd.RestartError) as ei:
        sd.Simulation.load(p)
    msg = str(ei.value)
    assert str(p) in msg, msg  # names the file
    for w in words:
        assert w in msg, msg
    return msg


def test_intact_bytes_load(small_bytes, tmp_path):
    p = tmp_path / "ok.restart"
    p.write_bytes(small_bytes)
    assert sd.Simulation.load(p).n > 10
    # the layout: magic, version, payload length, CRC-32 of the payload
    assert small_bytes[:8] == b"SINTDEM\0"
    assert struct.unpack("<Q", small_bytes[12:20])[0] == len(small_bytes) - HEADER
    assert struct.unpack("<I", small_bytes[20:24])[0] == zlib.crc32(small_bytes[HEADER:])


def test_empty_file(tmp_path):
    refuses(tmp_path, b"", "not a sinterdem restart")


def test_wrong_magic(small_bytes, tmp_path):
    refuses(tmp_path, b"PK\x03\x04" + small_bytes[4:], "magic")
    refuses(tmp_path, b"hello, world\n" * 10, "magic")


def test_other_version(small_bytes, tmp_path):
    d = bytearray(small_bytes)
    d[8:12] = struct.pack("<I", 99)
    refuses(tmp_path, d, "version 99")


@pytest.mark.parametrize("keep", [1, 7, 23, 24, 25, 1000, -1])
def test_truncated(small_bytes, tmp_path, keep):
    n = keep if keep > 0 else len(small_bytes) + keep
    msg = refuses(tmp_path, small_bytes[:n])
    # shorter than the magic cannot be told from another file; with the magic, it is truncated
    assert ("magic" in msg) if n < 8 else ("truncated" in msg), msg


def test_padded(small_bytes, tmp_path):
    refuses(tmp_path, small_bytes + b"\0", "padded")


@pytest.mark.parametrize("where", ["length", "crc", "payload_start", "payload_middle", "payload_end"])
def test_flipped_byte(small_bytes, tmp_path, where):
    k = {"length": 13, "crc": 21, "payload_start": HEADER, "payload_middle": (len(small_bytes) + HEADER) // 2,
         "payload_end": len(small_bytes) - 1}[where]
    d = bytearray(small_bytes)
    d[k] ^= 0x10
    msg = refuses(tmp_path, d)
    assert ("checksum" in msg) or ("truncated" in msg), msg


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(sd.RestartError, match="nothere"):
        sd.Simulation.load(tmp_path / "nothere.restart")
    with pytest.raises(sd.RestartError):
        sd.Simulation.load(tmp_path)


def test_corrupt_metadata_with_valid_checksum(small_bytes, tmp_path):
    """The metadata (JSON) is the payload's last field: replace it by non-JSON bytes of the same
    length and fix the checksum."""
    meta_len = len(_core.CoreSimulation.from_restart(small_bytes, 1)[1])
    assert meta_len > 2
    d = bytearray(small_bytes)
    d[len(d) - meta_len:] = b"\xff" * meta_len
    d[20:24] = struct.pack("<I", zlib.crc32(bytes(d[HEADER:])))
    refuses(tmp_path, d, "metadata")


def with_meta(data, meta: bytes) -> bytes:
    """The file with its metadata (the payload's last field: u64 length, then the bytes)
    replaced, its header's length and checksum made to hold again."""
    old = len(_core.CoreSimulation.from_restart(bytes(data), 1)[1])
    payload = bytes(data[HEADER:len(data) - old - 8]) + struct.pack("<Q", len(meta)) + meta
    return bytes(data[:12]) + struct.pack("<QI", len(payload), zlib.crc32(payload)) + payload


def test_metadata_that_does_not_fit_the_state_is_refused(small_bytes, tmp_path):
    """Valid JSON with a valid checksum, but not what `save` writes for this state (one species
    'grain', six walls): RestartError naming the key, not AttributeError or TypeError."""
    meta = json.loads(bytes(_core.CoreSimulation.from_restart(small_bytes, 1)[1]))
    assert meta["species_names"] == ["grain"] and len(meta["walls"]) == 6

    def edited(**kw):
        m = dict(meta, **kw)
        return with_meta(small_bytes, json.dumps({k: v for k, v in m.items() if v is not DROP}).encode())

    # the rewrite itself keeps the file loadable
    ok = tmp_path / "ok.restart"
    ok.write_bytes(edited())
    back = sd.Simulation.load(ok)
    assert back.species_names == ["grain"] and [w.name for w in back.walls] == meta["walls"]
    for data, words in [
        (with_meta(small_bytes, b"[1, 2]"), ("metadata is an array, not a JSON object",)),
        (with_meta(small_bytes, b"null"), ("metadata is null, not a JSON object",)),
        (with_meta(small_bytes, b'"text"'), ("a string, not a JSON object",)),
        (with_meta(small_bytes, b"3"), ("a number, not a JSON object",)),
        (edited(species_names=5), ("'species_names' = 5", "a list of names")),
        (edited(species_names="grain"), ("'species_names'", "a list of names")),
        (edited(species_names=[]), ("'species_names' holds 0 names for the file's 1 species",)),
        (edited(species_names=DROP), ("'species_names' holds 0 names",)),
        (edited(species_names=["grain", "sand"]), ("'species_names' holds 2 names",)),
        (edited(walls={"a": 1}), ("'walls'", "a list of names")),
        (edited(walls=meta["walls"][:5]), ("'walls' holds 5 names for the file's 6 walls",)),
        (edited(walls=meta["walls"] + ["extra"]), ("'walls' holds 7 names",)),
        (edited(seed="seven"), ("'seed' = 'seven'", "a whole number")),
        (edited(seed=-1), ("'seed' = -1",)),
        (edited(seed=2.5), ("'seed' = 2.5",)),
    ]:
        refuses(tmp_path, data, *words)


def test_repeated_species_names_are_refused(tmp_path):
    sim = sd.Simulation(box=((0, 0, 0), (4, 4, 4)), dt=1e-4, periodic=(True, True, False), seed=2)
    mat = sd.Material(**MAT)
    sim.add_species("a", mat)
    sim.add_species("b", mat)
    # two walls may share a name (an unnamed wall's default "wall1" and one named so): kept
    sim.add_wall((0, 0, 1), (0, 0, 0), mat, name="wall1")
    sim.add_wall((0, 0, -1), (0, 0, 4), mat)
    data = sim._core.to_restart(sim._meta_bytes())
    p = tmp_path / "two.restart"
    p.write_bytes(data)
    back = sd.Simulation.load(p)
    assert back.species_names == ["a", "b"] and [w.name for w in back.walls] == ["wall1", "wall1"]
    meta = json.loads(bytes(_core.CoreSimulation.from_restart(data, 1)[1]))
    meta["species_names"] = ["a", "a"]
    refuses(tmp_path, with_meta(data, json.dumps(meta).encode()), "'species_names' repeats 'a'")


def test_corrupt_box_is_a_restart_error(small_bytes, tmp_path):
    """A file whose box is inconsistent (hi < lo), with a valid checksum: RestartError."""
    d = bytearray(small_bytes)
    lo_x = struct.unpack("<d", d[HEADER:HEADER + 8])[0]
    d[HEADER + 24:HEADER + 32] = struct.pack("<d", lo_x - 1.0)  # hi.x below lo.x
    d[20:24] = struct.pack("<I", zlib.crc32(bytes(d[HEADER:])))
    refuses(tmp_path, d)


def test_structural_damage_with_valid_checksum_never_panics(small_bytes):
    """Bit flips with the checksum recomputed (a file damaged before it was written): loading
    either refuses with RestartError or gives a simulation whose next steps raise only
    sinterdem's ordinary errors; never InternalError (a panic), never a crash."""
    rng = np.random.default_rng(2)
    refused = loaded = 0
    for t in range(400):
        d = bytearray(small_bytes)
        # mostly the structural head of the payload (box, counts, materials, walls)
        k = HEADER + int(rng.integers(1500 if t % 4 else len(d) - HEADER))
        d[k] ^= 1 << int(rng.integers(8))
        d[20:24] = struct.pack("<I", zlib.crc32(bytes(d[HEADER:])))
        try:
            core, _ = _core.CoreSimulation.from_restart(bytes(d), 1)
        except sd.InternalError:
            raise
        except sd.SinterdemError:  # the class is checked in test_corrupt_box_is_a_restart_error
            refused += 1
            continue
        loaded += 1
        core.allow_large_dt = True
        try:
            core.run(2, 0)
        except sd.InternalError:
            raise
        except sd.SinterdemError:
            pass
    assert refused > 10 and loaded > 10
