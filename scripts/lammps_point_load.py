"""Point load on a settled 2D frictional disk packing, simulated with LAMMPS.

What it does: builds an x-periodic 2D layer of N polydisperse disks (diameters uniform in
[0.8, 1.2], area density 1, LJ units: lengths in mean diameters, g = 1 along -y) above a rigid
base (a row of frozen unit disks, centres at y = 0, so the base top is y = 0.5). Contacts are
Hookean normal and tangential springs with Coulomb friction (pair_style gran/hooke/history,
kt/kn = 2/7, mu = 0.5, velocity damping; after the initial fall also a weak drag, fix viscous).
The layer settles under gravity until it is at rest (kinetic energy per grain < 1e-10 m g d,
net force on every grain and on the whole layer < 1e-4 m g) and is dumped; then a small downward
force (3% of the mean contact force) is put on the surface grain nearest the middle of the top,
the packing relaxes again the same way and is dumped again. Finally the script checks, from the
dump files, that the change of the contact forces on the loaded grain balances the applied force
(and that the base carries the extra load), and exits 1 if the mismatch exceeds 5%.

Output in DIR: atoms_{unloaded,loaded}.dump (dump custom: id x y radius, sorted by id),
pairs_{unloaded,loaded}.dump (dump local: c_pp[1] c_pp[2] = patom1 patom2, c_pl[1..6] =
fx fy p1 p2 dx dy; for gran styles fx,fy is the normal force on atom patom1, p1,p2 the
tangential force on it, dx,dy = x_patom1 - x_patom2), run.json (parameters, energies, balance
check, LAMMPS version, the exact LAMMPS commands) and log.lammps.

Run:   python scripts/lammps_point_load.py --out DIR [--grains N] [--seed S] [--small]
Needs: the LAMMPS Python module with the GRANULAR package, e.g. `pip install lammps mpich`
(PyPI). That wheel's liblammps.so needs libmpi.so.12, which is not on the library path; the
script preloads it from the installed `mpich` distribution (or sys.prefix/lib). No numpy needed.
"""

import argparse
import ctypes
import glob
import json
import math
import os
import statistics
import sys
import time
from importlib import metadata

KN, KT_RATIO, MU = 2.0e4, 2.0 / 7.0, 0.5  # normal stiffness, kt/kn, friction coefficient
GAMMA_N, GAMMA_T = 100.0, 50.0  # damping (1/time): force = m_eff * gamma * relative velocity
VISC = 1.0  # drag -VISC*v on every grain after the initial fall (fix viscous): kills slow modes
DT, G, DENSITY, LOAD_FRACTION = 3.0e-4, 1.0, 1.0, 0.03
A = 1.25  # spacing of the initial square lattice (> largest diameter 1.2)
# Set-up. lj units: `lattice sq RHO` means reduced density, spacing 1/sqrt(RHO). Type 2 = the base
# row (frozen, spacing 1); type 1 = the grains, on a jittered lattice with spacing A, ids > LAST
# deleted. Base-base pairs are excluded; f = m a of each grain is monitored for equilibrium.
SETUP = """\
units lj
dimension 2
atom_style sphere
boundary p f p
comm_modify vel yes
region box block 0 {lx} -1 {ytop} -0.5 0.5 units box
create_box 2 box
lattice sq 1.0 origin 0.5 0.0 0.0
region baseR block 0 {lx} -0.1 0.1 -0.5 0.5 units box
create_atoms 2 region baseR
lattice sq {rho} origin 0.5 0.0 0.0
region fillR block 0 {lx} 1.0 {yfill} -0.5 0.5 units box
create_atoms 1 region fillR
group extra id > {last}
delete_atoms group extra
group base type 2
group mobile type 1
displace_atoms mobile random 0.01 0.01 0 {seed} units box
variable d atom 0.8+0.4*random(0,1,{seed2})
set type 1 diameter v_d
set type 2 diameter 1.0
set group all density/disc {density}
pair_style gran/hooke/history {kn} {kt} {gn} {gt} {mu} 1
pair_coeff * *
neighbor 0.2 bin
neigh_modify delay 0 exclude type 2 2
timestep {dt}
fix frz base freeze
fix int mobile nve/sphere disc
fix grav mobile gravity {g} vector 0 -1 0
fix e2d all enforce2d
compute ke mobile ke
compute rke mobile erotate/sphere
variable fmag atom sqrt(fx*fx+fy*fy)
compute fmax mobile reduce max v_fmag
compute fsum mobile reduce sum fx fy
thermo_style custom step atoms c_ke c_rke c_fmax c_fsum[2]
thermo 10000
compute pp all property/local patom1 patom2 cutoff radius
compute pl all pair/local fx fy p1 p2 dx dy cutoff radius"""
DUMP = """\
dump da all custom 1 {fa} id x y radius
dump_modify da sort id format float %.12g
dump dp all local 1 {fp} c_pp[1] c_pp[2] c_pl[1] c_pl[2] c_pl[3] c_pl[4] c_pl[5] c_pl[6]
dump_modify dp format float %.12g
run 0 post no
undump da
undump dp"""


def preload_mpi():
    """Make libmpi.so.12 (needed by the PyPI lammps wheel) loadable before importing lammps."""
    cands = []
    try:  # the `mpich` wheel ships lib/libmpi.so.12 in the environment's lib directory
        cands += [str(f.locate()) for f in metadata.files("mpich") or [] if f.name == "libmpi.so.12"]
    except metadata.PackageNotFoundError:
        pass
    cands += glob.glob(os.path.join(sys.prefix, "lib", "libmpi.so.12"))  # fallback
    cands.append("libmpi.so.12")  # last resort: whatever the library path offers
    for c in cands:
        try:
            ctypes.CDLL(c, mode=ctypes.RTLD_GLOBAL)
            return
        except OSError:
            continue
    sys.exit("libmpi.so.12 not found: `pip install mpich` or put MPI on LD_LIBRARY_PATH")


def read_dump(path):
    """Rows (dicts) of a single-snapshot LAMMPS dump (custom or local)."""
    with open(path) as fh:
        lines = fh.read().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith(("ITEM: ATOMS", "ITEM: ENTRIES")))
    cols = lines[k].split()[2:]
    return [dict(zip(cols, map(float, ln.split()))) for ln in lines[k + 1 :] if ln.strip()]


def contact_forces(pairs):
    """(i, j, force on i from j (normal + tangential), fn, ft) for every listed contact."""
    out = []
    for r in pairs:
        fn, ft = (r["c_pl[1]"], r["c_pl[2]"]), (r["c_pl[3]"], r["c_pl[4]"])
        out.append(
            (int(r["c_pp[1]"]), int(r["c_pp[2]"]), (fn[0] + ft[0], fn[1] + ft[1]), math.hypot(*fn), math.hypot(*ft))
        )
    return out


def force_on(cf, ids):
    """Sum of the contact forces from outside on the atoms `ids`, and the number of contacts."""
    fx = fy = 0.0
    n = 0
    for i, j, f, _, _ in cf:
        if (i in ids) != (j in ids):
            s = 1.0 if i in ids else -1.0  # Newton's third law for the partner
            fx, fy, n = fx + s * f[0], fy + s * f[1], n + 1
    return fx, fy, n


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--grains", type=int, default=3000, help="number of mobile disks")
    ap.add_argument("--seed", type=int, default=12345, help="random seed (positive)")
    ap.add_argument("--small", action="store_true", help="quick run with 400 grains")
    args = ap.parse_args()
    n = 400 if args.small else args.grains
    os.makedirs(args.out, exist_ok=True)
    t0 = time.time()
    preload_mpi()
    from lammps import lammps

    lmp = lammps(cmdargs=["-log", os.path.join(args.out, "log.lammps"), "-screen", "none", "-nocite"])
    commands = []

    def cmd(s):
        commands.append(s)
        lmp.command(s)

    lx = 5 * max(2, round(math.sqrt(n) / 5))  # box width: integer (base) and a multiple of A
    nx = round(lx / A)
    rows = math.ceil(n / nx)
    ytop = A * rows + 5.0
    nbase = lx
    setup = SETUP.format(
        lx=lx, ytop=ytop, rho=1 / A**2, yfill=A * rows + 0.5, last=nbase + n, seed=args.seed, seed2=args.seed + 1,
        density=DENSITY, kn=KN, kt=KN * KT_RATIO, gn=GAMMA_N, gt=GAMMA_T, mu=MU, dt=DT, g=G,
    )  # fmt: skip
    for s in setup.splitlines():
        cmd(s)
    assert lmp.get_natoms() == nbase + n, (lmp.get_natoms(), nbase, n)
    mg = DENSITY * math.pi * 0.25 * G  # weight of a mean grain (= m g d, d = 1, as an energy)

    def relax(min_steps, max_steps, tol=1e-10, ftol=1e-4, chunk=2000):
        """Run until KE per grain < tol m g d, and the largest net force on a grain and the net
        force on the whole layer (KE alone is fooled by turning points of a collective
        oscillation) are < ftol m g."""
        steps = 0
        while True:
            cmd(f"run {chunk} post no")
            steps += chunk
            ke, rke = lmp.extract_compute("ke", 0, 0), lmp.extract_compute("rke", 0, 0)
            fsum = lmp.extract_compute("fsum", 0, 1)
            res = dict(steps=steps, ke_trans=ke, ke_rot=rke, ke_per_grain_over_mgd=(ke + rke) / n / mg,
                       max_net_force_over_mg=lmp.extract_compute("fmax", 0, 0) / mg,
                       layer_net_force_over_mg=math.hypot(fsum[0], fsum[1]) / mg)  # fmt: skip
            fres = max(res["max_net_force_over_mg"], res["layer_net_force_over_mg"])
            done = res["ke_per_grain_over_mgd"] < tol and fres < ftol
            if steps >= min_steps and (done or steps >= max_steps):
                return dict(res, converged=done)

    def dump(tag):
        fa, fp = (os.path.join(args.out, f"{k}_{tag}.dump") for k in ("atoms", "pairs"))
        for s in DUMP.format(fa=fa, fp=fp).splitlines():
            cmd(s)
        return {int(r["id"]): r for r in read_dump(fa)}, contact_forces(read_dump(fp))

    cmd("run 40000 post no")  # free fall and collapse of the loose lattice
    cmd(f"fix visc mobile viscous {VISC}")  # static equilibria are unchanged by the drag
    settle = relax(min_steps=20000, max_steps=400000)
    settle["steps"] += 40000
    atoms_u, cf_u = dump("unloaded")
    mobile = {k: r for k, r in atoms_u.items() if k > nbase}
    # surface: highest grain top in x-bins of width 2; load the highest grain near x = lx/2
    bins = {}
    for r in mobile.values():
        b = int(r["x"] // 2.0)
        bins[b] = max(bins.get(b, -1e9), r["y"] + r["radius"])
    surface_y = statistics.median(bins.values())
    near = [r for r in mobile.values() if abs(r["x"] - lx / 2) < 1.5]
    lid = int(max(near, key=lambda r: r["y"] + r["radius"])["id"])
    mean_f = statistics.fmean(math.hypot(*c[2]) for c in cf_u)
    p = LOAD_FRACTION * mean_f
    for s in [f"group load id {lid}", f"fix push load addforce 0.0 {-p} 0.0"]:
        cmd(s)
    load = relax(min_steps=20000, max_steps=400000)
    atoms_l, cf_l = dump("loaded")

    # balance check: sum over the loaded grain's contacts of (loaded - unloaded) force = -F
    fu, fl = force_on(cf_u, {lid}), force_on(cf_l, {lid})
    base = set(range(1, nbase + 1))  # whole-network check: the base carries the extra P too
    bu, bl = force_on(cf_u, base), force_on(cf_l, base)
    force = (0.0, -p)
    dfx, dfy = fl[0] - fu[0], fl[1] - fu[1]
    mismatch = math.hypot(dfx + force[0], dfy + force[1]) / p
    w = DENSITY * math.pi * atoms_u[lid]["radius"] ** 2 * G
    sliding = [sum(1 for c in cf if c[3] > 0 and c[4] >= 0.999 * MU * c[3]) for cf in (cf_u, cf_l)]
    move = max(math.hypot(atoms_l[k]["x"] - r["x"], atoms_l[k]["y"] - r["y"]) for k, r in mobile.items())
    # fmt: off
    info = {
        "units": "lj", "dimension": 2, "n_grains": n, "n_base": nbase, "box_x": [0, lx],
        "diameters": [0.8, 1.2], "density_area": DENSITY, "timestep": DT,
        "loaded_atom_id": lid, "applied_force": [*force, 0.0],
        "applied_over_mean_contact_force": LOAD_FRACTION, "mean_contact_force_unloaded": mean_f,
        "gravity": {"magnitude": G, "vector": [0, -1, 0]},
        "pair_style": "gran/hooke/history", "kn": KN, "kt": KN * KT_RATIO, "kt_over_kn": KT_RATIO,
        "friction": MU,
        "damping": {"gamma_n": GAMMA_N, "gamma_t": GAMMA_T, "dampflag": 1,
                    "meaning": "force = m_eff * gamma * relative velocity",
                    "viscous_drag": VISC, "viscous_meaning": "force = -drag * v (fix viscous)"},
        "base_y": 0.5, "base": "row of frozen disks, diameter 1, centres y=0 (fix freeze)",
        "surface_y": surface_y, "settle": settle, "load_relax": load,
        "balance": {"contacts_unloaded": fu[2], "contacts_loaded": fl[2],
                    "delta_contact_force_on_loaded_grain": [dfx, dfy], "relative_mismatch": mismatch,
                    "residual_unloaded_over_P": math.hypot(fu[0], fu[1] - w) / p,
                    "residual_loaded_over_P": math.hypot(fl[0], fl[1] - w - p) / p,
                    "base_reaction_change_mismatch": math.hypot(bl[0] - bu[0], bl[1] - bu[1] + p) / p},
        "sliding_contacts": {"unloaded": sliding[0], "loaded": sliding[1], "total": len(cf_u)},
        "max_displacement_loaded_vs_unloaded": move,
        "lammps_version": lmp.version(), "seed": args.seed,
        "lammps_wheel": next((d.version for d in metadata.distributions() if d.metadata["Name"] == "lammps"), None),
        "wall_time_s": round(time.time() - t0, 1), "commands": commands,
    }
    # fmt: on
    with open(os.path.join(args.out, "run.json"), "w") as fh:
        json.dump(info, fh, indent=1)
    lmp.close()
    print(
        f"grain {lid}: P = {p:.4g}, balance mismatch {mismatch:.2e} (relative), "
        f"KE/grain/mgd {settle['ke_per_grain_over_mgd']:.2e} / {load['ke_per_grain_over_mgd']:.2e}, "
        f"{info['wall_time_s']} s"
    )
    return 0 if mismatch < 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
