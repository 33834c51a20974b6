"""fibernet against OpenMM on the same frozen network: energy check, then ms per step.

    python benchmarks/vs_openmm.py [--config configs/paper.toml] [--steps 200]
                                   [--threads 1,2] [--set section.key=value ...]

Needs ``openmm`` (``pip install openmm``), a benchmark-only extra.

The network is built and relaxed briefly (``--relax-steps`` at rate 0), then frozen:
its live nodes become particles, every strand ``net.strands()`` a bond of a
``CustomBondForce`` with its own n, and every pair of consecutive strands along a
fiber an angle of a ``CustomAngleForce``, both on the minimum image of the periodic
box. With ``c0 = r0/n0`` and theta OpenMM's vertex angle (cos theta = -cos of the
angle between consecutive strand vectors, which fibernet uses):

    stretch  0.5*k_e*(r/n - c0)^2      ("paper"; "hookean": 0.5*k_e*n*(r/n - c0)^2)
    bend     0.5*k_b*(cos(theta) + 1)^2

1. Energy check: ``Simulation.evaluate()`` against the OpenMM Reference platform
   (double precision); relative difference must be below 1e-10 (exit status 1
   otherwise). An independent numpy evaluation from ``net.strand_vectors()`` is
   compared with both, and the node forces with OpenMM's to 1e-8 of the largest
   force (OpenMM goes through d/dtheta, ill-conditioned at nearly straight bends,
   where ~1e-12 differences are normal). Strands with a strand-vector component of
   at least half the box edge have no valid minimum image: they (and the bends
   using them) are counted, reported and left out of both sides of the check.
2. Timing, for each thread count and the same number of steps (best of ``--repeat``
   after a warm-up):
   - OpenMM CPU platform (``Threads`` property), overdamped Euler CustomIntegrator
     ``x = x + dt*f/zeta``, fixed box (OpenMM 8.6's CPU platform has no kernels of its
     own for custom bonded forces or CustomIntegrator and runs its Reference ones, so
     this column hardly changes with ``Threads``);
   - fibernet frozen topology: same network, ``model.F_y_slide=1e30`` (no sliding),
     ``numerics.topology_every=1e9`` (no topology passes), ``model.F_y=0`` (every node
     moves, as in plain Euler; fibernet's step stays linearly implicit,
     ``dt/(zeta + dt K)``), fixed box (rate 0);
   - fibernet full model: the config as is, at the compression rate.
   Speed-up = OpenMM time / fibernet time (> 1: fibernet faster); the issue's
   fibernet/OpenMM time ratios are the reciprocals and are printed too.
"""

import argparse
import sys
import time

import numba
import numpy as np

try:
    import openmm as mm
    from openmm import unit
except ImportError:  # pragma: no cover - benchmark-only dependency
    sys.exit("vs_openmm.py needs OpenMM: pip install openmm")

from fibernet.config import load_config
from fibernet.engine import Simulation
from fibernet.kernels.forces import gather_nodes

FROZEN = ["model.F_y_slide=1e30", "numerics.topology_every=1000000000", "model.F_y=0"]
TOL = 1e-10  # energies (the bound)
TOL_FORCE = 1e-8  # forces: OpenMM differentiates in theta, which loses digits at straight bends


# ---- freezing the network ---------------------------------------------------------------
def freeze(net):
    """Particles, bonds and angles of the current network, with minimum-image validity.

    Returns a dict: ``ids`` (live node ids; particle k is node ids[k]), ``pos`` (N, 3)
    unwrapped positions, ``edges``, ``bonds`` (S, 2) particle indices, ``n`` (S,),
    ``vec`` (S, 3) true strand vectors, ``angles`` (B, 3) particle indices
    (outer, vertex, outer), ``angle_strands`` (B, 2) strand indices, ``ok_bond``,
    ``ok_angle`` (minimum image equals the true strand vector).
    """
    ids = np.nonzero(net.node_alive)[0]
    index = np.full(net.node_capacity, -1, np.int64)
    index[ids] = np.arange(ids.size)
    a, b, n, f, img, j = net.strands()
    vec = net.strand_vectors()
    sid = np.full((net.n_fibers, net.z_capacity + 1), -1, np.int64)
    sid[f, j] = np.arange(a.size)
    # bends at interior slots k = 1..Z-2, between strand entries k and k+1
    fa, ka = np.nonzero(np.arange(net.z_capacity)[None, :] < (net.Z[:, None] - 1))
    keep = ka >= 1
    fa, ka = fa[keep], ka[keep]
    angle_strands = np.stack([sid[fa, ka], sid[fa, ka + 1]], axis=1)
    angles = np.stack(
        [
            index[net.fib_nodes[fa, ka - 1]],
            index[net.fib_nodes[fa, ka]],
            index[net.fib_nodes[fa, ka + 1]],
        ],
        axis=1,
    )
    assert np.all(angle_strands >= 0) and np.all(angles >= 0)
    bonds = np.stack([index[a], index[b]], axis=1)
    assert np.all(bonds >= 0)
    ok_bond = np.all(np.abs(vec) < 0.5 * net.edges, axis=1)
    ok_angle = ok_bond[angle_strands].all(axis=1)
    return dict(
        ids=ids,
        pos=net.R[ids].copy(),
        edges=net.edges.copy(),
        bonds=bonds,
        n=n.copy(),
        vec=vec,
        angles=angles,
        angle_strands=angle_strands,
        ok_bond=ok_bond,
        ok_angle=ok_angle,
    )


def numpy_energy(fz, m, bond_mask, angle_mask):
    """Stretch and bend energy of the selected strands and bends, from the strand vectors."""
    c0 = m.r0 / m.n0
    d = fz["vec"]
    r = np.sqrt(np.einsum("ij,ij->i", d, d))
    n = fz["n"]
    e = r / n - c0
    us = 0.5 * m.k_e * e * e if m.stretch == "paper" else 0.5 * m.k_e * n * e * e
    s1, s2 = fz["angle_strands"][:, 0], fz["angle_strands"][:, 1]
    c = np.einsum("ij,ij->i", d[s1], d[s2]) / (r[s1] * r[s2])
    ub = 0.5 * m.k_b * (c - 1.0) ** 2 if m.k_b > 0.0 else np.zeros_like(c)
    return float(us[bond_mask].sum()), float(ub[angle_mask].sum())


# ---- the same network in OpenMM ----------------------------------------------------------
def openmm_system(fz, m, bond_mask, angle_mask):
    """System with the strands as a CustomBondForce (group 0), bends as a CustomAngleForce (group 1)."""
    system = mm.System()
    for _ in range(fz["pos"].shape[0]):
        system.addParticle(1.0)  # masses unused by the overdamped integrator
    L = fz["edges"]
    system.setDefaultPeriodicBoxVectors(
        mm.Vec3(L[0], 0, 0), mm.Vec3(0, L[1], 0), mm.Vec3(0, 0, L[2])
    )

    if m.stretch == "paper":
        stretch = mm.CustomBondForce("0.5*k_e*(r/n - c0)^2")
    else:
        stretch = mm.CustomBondForce("0.5*k_e*n*(r/n - c0)^2")
    stretch.addGlobalParameter("k_e", m.k_e)
    stretch.addGlobalParameter("c0", m.r0 / m.n0)
    stretch.addPerBondParameter("n")
    for (i, j), n in zip(fz["bonds"][bond_mask], fz["n"][bond_mask]):
        stretch.addBond(int(i), int(j), [float(n)])
    stretch.setUsesPeriodicBoundaryConditions(True)
    stretch.setForceGroup(0)
    system.addForce(stretch)

    bend = mm.CustomAngleForce("0.5*k_b*(cos(theta) + 1)^2")
    bend.addGlobalParameter("k_b", m.k_b)
    for i, j, k in fz["angles"][angle_mask]:
        bend.addAngle(int(i), int(j), int(k), [])
    bend.setUsesPeriodicBoundaryConditions(True)
    bend.setForceGroup(1)
    system.addForce(bend)
    return system


def overdamped_euler(dt, zeta):
    integ = mm.CustomIntegrator(dt)
    integ.addGlobalVariable("zeta", zeta)
    integ.addComputePerDof("x", "x + dt*f/zeta")
    return integ


def openmm_context(system, fz, dt, zeta, platform, props):
    ctx = mm.Context(
        system, overdamped_euler(dt, zeta), mm.Platform.getPlatformByName(platform), props
    )
    ctx.setPositions(fz["pos"])  # plain floats: nm, i.e. reduced units
    return ctx


def openmm_energy(ctx, group):
    e = ctx.getState(getEnergy=True, groups={group}).getPotentialEnergy()
    return e.value_in_unit(unit.kilojoule_per_mole)


# ---- checks ---------------------------------------------------------------------------------
def rel(a, b):
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def energy_check(sim, fz, system, cfg):
    m = cfg.model
    ok_b, ok_a = fz["ok_bond"], fz["ok_angle"]
    all_b, all_a = np.ones_like(ok_b), np.ones_like(ok_a)
    es, eb, _ = sim.evaluate()
    np_all = numpy_energy(fz, m, all_b, all_a)
    np_sub = numpy_energy(fz, m, ok_b, ok_a)
    ctx = openmm_context(system, fz, cfg.numerics.dt, m.zeta, "Reference", {})
    om = (openmm_energy(ctx, 0), openmm_energy(ctx, 1))

    excluded = int((~ok_b).sum())
    if excluded == 0:
        ref, ref_name = (es, eb), "fibernet evaluate()"
    else:
        ref, ref_name = np_sub, "numpy subset"
    print(f"energy check (OpenMM {mm.__version__} Reference platform, double precision):")
    if excluded:
        print(
            f"  {excluded} of {ok_b.size} strands have a component >= half the box edge (no valid "
            f"minimum image); they and {int((~ok_a).sum())} bends using them are left out of the "
            f"comparison with OpenMM"
        )
    else:
        print(
            f"  every strand-vector component is below half the box edge: all {ok_b.size} strands "
            f"and {ok_a.size} bends compared"
        )
    rows = [("fibernet evaluate()", es, eb), ("numpy, all strands", *np_all)]
    if excluded:
        rows.append(("numpy, subset", *np_sub))
    rows.append(("OpenMM Reference", *om))
    print(f"  {'':22} {'stretch':>22} {'bend':>22} {'total':>22}")
    for name, a, b in rows:
        print(f"  {name:22} {a:22.15e} {b:22.15e} {a + b:22.15e}")
    checks = [
        ("fibernet evaluate() vs numpy (all strands)", rel(es + eb, sum(np_all))),
        (f"{ref_name} vs OpenMM: total", rel(sum(ref), sum(om))),
        (f"{ref_name} vs OpenMM: stretch", rel(ref[0], om[0])),
        (f"{ref_name} vs OpenMM: bend", rel(ref[1], om[1])),
    ]
    # forces, on the particles that no left-out strand or bend touches
    gather_nodes(sim.net.node_alive, sim.ws.fnode, sim.ws.Fn, sim.ws.Kn)  # evaluate() filled fnode
    f_fib = sim.ws.Fn[fz["ids"]]
    f_omm = np.asarray(
        ctx.getState(getForces=True)
        .getForces(asNumpy=True)
        .value_in_unit(unit.kilojoule_per_mole / unit.nanometer)
    )
    clean = np.ones(f_fib.shape[0], bool)
    clean[fz["bonds"][~ok_b].ravel()] = False
    clean[fz["angles"][~ok_a].ravel()] = False
    df = np.abs(f_fib[clean] - f_omm[clean]).max() / max(np.abs(f_fib[clean]).max(), 1e-300)
    del ctx
    worst = 0.0
    for name, d in checks:
        print(f"  relative difference {name}: {d:.3e}")
        worst = max(worst, d) if np.isfinite(d) else np.inf
    print(
        f"  relative difference forces, max |dF| / max |F| ({int(clean.sum())} particles): {df:.3e}"
    )
    passed = worst <= TOL and df <= TOL_FORCE
    print(
        f"  {'PASS' if passed else 'FAIL'}: largest energy difference {worst:.3e} (bound {TOL:g}), "
        f"forces {df:.3e} (bound {TOL_FORCE:g})"
    )
    return passed


# ---- timing -----------------------------------------------------------------------------------
def time_openmm(system, fz, cfg, threads, steps, warmup, repeat):
    ctx = openmm_context(
        system, fz, cfg.numerics.dt, cfg.model.zeta, "CPU", {"Threads": str(threads)}
    )
    integ = ctx.getIntegrator()
    integ.step(warmup)
    ctx.getState()
    best = float("inf")
    for _ in range(repeat):
        ctx.setPositions(fz["pos"])
        ctx.getState()
        t0 = time.perf_counter()
        integ.step(steps)
        ctx.getState()  # forces completion
        best = min(best, time.perf_counter() - t0)
    del ctx
    return best / steps


def time_fibernet(cfg, base, steps, warmup, repeat, rate):
    best = float("inf")
    for _ in range(repeat):
        sim = Simulation(cfg, net=base.net.copy())
        # nonzero global step: a frozen run (topology_every = 1e9) never hits a topology pass;
        # the full model keeps its phase of passes every topology_every steps
        sim.clock.step = max(base.clock.step, 1)
        sim.advance(warmup, cfg.numerics.dt, rate)
        t0 = time.perf_counter()
        sim.advance(steps, cfg.numerics.dt, rate)
        best = min(best, time.perf_counter() - t0)
    return best / steps


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--config", default="configs/paper.toml")
    ap.add_argument("--steps", type=int, default=200, help="timed steps per run (default 200)")
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts (default 1,2)")
    ap.add_argument(
        "--relax-steps",
        type=int,
        default=200,
        help="steps of relaxation (rate 0) before freezing (default 200)",
    )
    ap.add_argument(
        "--warmup", type=int, default=20, help="untimed steps before each run (default 20)"
    )
    ap.add_argument(
        "--repeat", type=int, default=2, help="runs per timing; the best is kept (default 2)"
    )
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    threads = [int(t) for t in a.threads.split(",") if t.strip()]
    usable = [t for t in threads if 1 <= t <= numba.config.NUMBA_NUM_THREADS]
    if len(usable) < len(threads):
        print(
            f"note: skipping thread counts {sorted(set(threads) - set(usable))} "
            f"(numba has {numba.config.NUMBA_NUM_THREADS})"
        )

    cfg = load_config(a.config, a.overrides)
    cfg_frozen = load_config(a.config, a.overrides + FROZEN)
    dt = cfg.numerics.dt
    base = Simulation(cfg)
    base.advance(max(a.relax_steps, 1), dt, 0.0)

    fz = freeze(base.net)
    system = openmm_system(fz, cfg.model, fz["ok_bond"], fz["ok_angle"])
    n_nodes, n_strands, n_bends = fz["pos"].shape[0], fz["bonds"].shape[0], fz["angles"].shape[0]
    print(f"config {a.config} {' '.join(a.overrides)}".rstrip())
    print(
        f"network after {max(a.relax_steps, 1)} relaxation steps: {n_nodes} nodes, {n_strands} strands, "
        f"{n_bends} bends, {base.net.n_fibers} fibers, box {' x '.join(f'{e:g}' for e in fz['edges'])}, "
        f"stretch {cfg.model.stretch!r}, k_e = {cfg.model.k_e:g}, k_b = {cfg.model.k_b:g}, "
        f"c0 = r0/n0 = {cfg.model.r0 / cfg.model.n0:g}"
    )
    if not energy_check(base, fz, system, cfg):
        sys.exit(1)

    rate = cfg.compress.rate
    print(
        f"\ntiming: {a.steps} steps, dt = {dt:g}, best of {a.repeat} after {a.warmup} warm-up steps"
    )
    print(
        f"  OpenMM {mm.__version__} CPU platform: CustomBondForce + CustomAngleForce, overdamped Euler x += dt*f/zeta, fixed box"
    )
    print(
        f"  fibernet frozen: --set {' --set '.join(FROZEN)}, rate 0 (no sliding, topology or yield)"
    )
    print(
        f"  fibernet full: the config as is, rate {rate:g} (topology every "
        f"{cfg.numerics.topology_every} steps)"
    )
    rows = []
    for t in usable:
        numba.set_num_threads(t)
        t_omm = time_openmm(system, fz, cfg, t, a.steps, a.warmup, a.repeat)
        t_frz = time_fibernet(cfg_frozen, base, a.steps, a.warmup, a.repeat, 0.0)
        t_full = time_fibernet(cfg, base, a.steps, a.warmup, a.repeat, rate)
        rows.append((t, t_omm, t_frz, t_full))
    print(
        f"\n{'threads':>7} {'OpenMM ms/step':>14} {'frozen ms/step':>14} {'full ms/step':>12}"
        f" {'speed-up frozen':>15} {'speed-up full':>13} {'frozen/OpenMM':>13} {'full/OpenMM':>11}"
    )
    for t, t_omm, t_frz, t_full in rows:
        print(
            f"{t:>7} {t_omm * 1e3:14.3f} {t_frz * 1e3:14.3f} {t_full * 1e3:12.3f}"
            f" {t_omm / t_frz:14.2f}x {t_omm / t_full:12.2f}x {t_frz / t_omm:13.3f} {t_full / t_omm:11.3f}"
        )
    print(
        "speed-up = OpenMM time / fibernet time (> 1: fibernet faster); "
        "frozen/OpenMM and full/OpenMM are fibernet/OpenMM time ratios (< 1: fibernet faster)"
    )
    # issue 15's targets (the first pass's were 5x frozen and a full model faster
    # than OpenMM's frozen step): frozen 15x / 20x, full 10x / 15x, on 1 / 2 threads
    goals = {1: (15.0, 10.0), 2: (20.0, 15.0)}
    for t, t_omm, t_frz, t_full in rows:
        if t not in goals:
            continue
        g_frz, g_full = goals[t]
        s_frz, s_full = t_omm / t_frz, t_omm / t_full
        print(
            f"targets, {t} thread{'s' if t > 1 else ''}: frozen {s_frz:.2f}x "
            f"({'meets' if s_frz >= g_frz else 'misses'} >= {g_frz:g}x), full model "
            f"{s_full:.2f}x ({'meets' if s_full >= g_full else 'misses'} >= {g_full:g}x)"
        )


if __name__ == "__main__":
    main()
