"""The linear spring-dashpot law (contact.normal: hooke; Cundall & Strack 1979, LAMMPS `hooke`).

Oracles: the damped oscillator m* x'' = -k_n x - c_n x' of a head-on collision,
c_n = 2 sqrt(k_n m*) (-ln e) / sqrt(pi^2 + ln^2 e): unclipped it rebounds with
exactly e after t_c = pi / sqrt(k_n / m* - (c_n / 2 m*)^2); clipped at F_n = 0 it
ends where k_n x = -c_n x' (closed form, workbench.physics, checked here against an
RK4 integration). A resting column's contact k from the top carries k m g, so its
overlap is k m g / k_n. The LAMMPS translation is `hooke k_n c ... damping tsuji`,
LAMMPS's alpha sqrt(m* k_n) dashpot with alpha = 2 |beta| (run by the real lmp).
"""
import math
import re
import shutil
import subprocess
from types import SimpleNamespace

import numpy as np
import pytest

from helpers import explicit_tree, make_run
from workbench import physics, preset
from workbench.contact_laws import NORMAL_LAWS, contact_laws, normal_law
from workbench.errors import PresetError
from workbench.exports.lammps import lammps_damping_coefficient, lammps_laws, lammps_tsuji_coefficient, tsuji_polynomial

R1, R2, RHO, Y, NU, V, K_N = 2.0e-3, 1.5e-3, 2500.0, 2.0e7, 0.3, 0.7, 1.0e4
G = 9.81


def _mass(r):
    return RHO * 4.0 / 3.0 * math.pi * r ** 3


def _hooke(**extra):
    return {"normal": "hooke", "stiffness": K_N, **extra}


# ------------------------------------------------------------------ closed forms
def _rk4_clipped(zeta: float, n: int = 20000) -> tuple[float, float]:
    """COR and duration (omega_0 = v0 = 1) of x'' = -max(x + 2 zeta x', 0), by RK4 until the force vanishes."""
    def acc(x, v):
        return -max(x + 2.0 * zeta * v, 0.0)
    dt, x, v, t = 4.0 / n, 0.0, 1.0, 0.0
    while True:
        k1 = (v, acc(x, v))
        k2 = (v + 0.5 * dt * k1[1], acc(x + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1]))
        k3 = (v + 0.5 * dt * k2[1], acc(x + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1]))
        k4 = (v + dt * k3[1], acc(x + dt * k3[0], v + dt * k3[1]))
        f_before = x + 2.0 * zeta * v
        x += dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v += dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        t += dt
        f = x + 2.0 * zeta * v
        if v < 0.0 and f <= 0.0:
            return -v, t - dt * f / (f - f_before)


@pytest.mark.parametrize("e", [0.05, 0.2, 0.5, 0.9])
def test_damping_calibration_is_exact(e):
    """Unclipped: e = exp(-pi zeta / sqrt(1 - zeta^2)) with zeta = -beta(e); clipped: the closed form,
    which an RK4 integration of the clipped oscillator reproduces to 1e-6."""
    beta = physics.hooke_beta(e, False)
    assert physics.hooke_restitution(beta) == pytest.approx(e, rel=1e-12)
    le = math.log(e)
    m, k = 3.0e-5, 2.0e4
    assert physics.hooke_damping(k, m, beta) == pytest.approx(2.0 * math.sqrt(k * m) * -le / math.sqrt(math.pi ** 2 + le ** 2),
                                                              rel=1e-12)
    c = physics.hooke_damping(k, m, beta)
    assert physics.hooke_contact_time(k, m, beta) == pytest.approx(math.pi / math.sqrt(k / m - (c / (2 * m)) ** 2), rel=1e-12)
    if e < physics.HOOKE_CLIPPED_COR_FLOOR:
        with pytest.raises(ValueError, match="clip_tensile"):
            physics.hooke_beta(e, True)
        return
    beta_c = physics.hooke_beta(e, True)
    assert beta_c < beta, "clipping loses the tensile end of the dashpot: more damping is needed"
    assert physics.hooke_clipped_restitution(beta_c) == pytest.approx(e, rel=1e-12)
    cor, t_w = _rk4_clipped(-beta_c)
    assert cor == pytest.approx(e, rel=1e-6)
    assert physics.hooke_clipped_contact_time(k, m, beta_c) * math.sqrt(k / m) == pytest.approx(t_w, rel=1e-5)


def test_clipped_floor_is_critical_damping():
    """The clipped COR falls with zeta to exp(-2) at zeta = 1 (RK4 at zeta = 1 - 1e-9)."""
    assert physics.HOOKE_CLIPPED_COR_FLOOR == math.exp(-2.0)
    assert _rk4_clipped(1.0 - 1e-9)[0] == pytest.approx(math.exp(-2.0), rel=1e-6)


# ------------------------------------------------------------------ the engine's collision
def _collide(e, clip=False, steps_per_contact=1000):
    """COR, contact duration, m* and the run's rule of a head-on hooke collision (R1 at V onto R2)."""
    gap = 1e-7
    tree = explicit_tree([[0.05 - R1 - gap, 0.05], [0.05 + R2 + gap, 0.05]], [[V, 0.0], [0.0, 0.0]],
                         radius=R1, young=Y, restitution=e, density=RHO, poisson=NU, friction=0.3,
                         contact=_hooke(clip_tensile=clip),
                         timestep={"v_max": V, "steps_per_contact": steps_per_contact})
    tree["grains"][0]["radii"] = [R1, R2]
    del tree["grains"][0]["radius"]
    run = make_run(tree)
    run.start()
    w = run.world
    dt = float(w.dt[None])
    t, t_in, t_out, prev = 0.0, None, None, -2 * gap
    for _ in range(100000):
        w.step(1)
        t += dt
        p = w.state()["element_position"]
        delta = R1 + R2 - float(np.hypot(*(p[1] - p[0])))
        if prev <= 0.0 < delta and t_in is None:
            t_in = t - dt * delta / (delta - prev)
        if t_in is not None and prev > 0.0 >= delta:
            t_out = t - dt * delta / (delta - prev)
            break
        prev = delta
    assert t_out is not None, "the contact did not end"
    w.step(5)
    vel = w.state()["cluster_velocity"]
    m1, m2 = _mass(R1), _mass(R2)
    return -(vel[0, 0] - vel[1, 0]) / V, t_out - t_in, m1 * m2 / (m1 + m2), run.ctl.timestep


def _step_bound(beta: float, steps: int) -> float:
    """The COR's resolution at `steps` a contact: the dashpot's force jumps by c_n v at contact onset
    (and, unclipped, at its end), which a step places within c_n dt / m* = 2 zeta pi / steps of the
    impulse m* v (measured at 100 to 800 steps: within a third of it, its sign with the entry phase)."""
    return 2.0 * abs(beta) * math.pi / steps


@pytest.mark.parametrize("e", [0.05, 0.3, 0.9])
def test_head_on_restitution_and_contact_time_are_exact(ti_cpu, e):
    """Unclipped: the COR is e within the step's resolution, and the overlap lasts t_c = pi / omega_d
    to 1e-4 (second order: 1.4e-4 at 200 steps a contact, 8e-6 at 800, e = 0.05)."""
    steps = 1000
    cor, tc, m_eff, _ = _collide(e, steps_per_contact=steps)
    beta = physics.beta_of_restitution(e)
    assert cor == pytest.approx(e, rel=_step_bound(beta, steps)), f"realised COR {cor:.6f}, asked {e}"
    ref = physics.hooke_contact_time(K_N, m_eff, beta)
    assert tc == pytest.approx(ref, rel=1e-4), f"contact time {tc:.6e} s, pi / omega_d = {ref:.6e} s"


def test_clipped_head_on_realises_e(ti_cpu):
    """Clipped (contact.clip_tensile): the calibrated dashpot realises e; the force ends at k x = -c x',
    with the overlap still positive (the bodies part before the springs relax)."""
    e, steps = 0.3, 1000
    cor, tc, m_eff, _ = _collide(e, clip=True, steps_per_contact=steps)
    beta = physics.hooke_beta(e, True)
    assert cor == pytest.approx(e, rel=_step_bound(beta, steps)), f"realised COR {cor:.6f}, asked {e}"
    assert tc > physics.hooke_clipped_contact_time(K_N, m_eff, beta)


def test_rule_time_step_is_the_contact_time(ti_cpu):
    """The rule's t_c is the lightest grain's: m* = m2 / 2 grain-grain (shorter than m2 on the wall),
    dt = t_c / steps_per_contact; no Rayleigh bound (k_n is not Young's modulus)."""
    *_, ts = _collide(0.3, steps_per_contact=50)
    beta = physics.beta_of_restitution(0.3)
    assert ts.contact_time == pytest.approx(physics.hooke_contact_time(K_N, 0.5 * _mass(R2), beta), rel=1e-12)
    assert ts.dt_rule == pytest.approx(ts.contact_time / 50, rel=1e-12)
    assert ts.rule_limit == "contact"


# ------------------------------------------------------------------ statics
def test_static_column_overlaps_are_k_m_g_over_k_n(ti_cpu):
    """10 disks on the floor at rest: contact k from the top overlaps k m g / k_n, the floor n m g / k_n
    (walls of the grains' material take the same k_n), to 1e-6."""
    r, n, x0 = 2.0e-3, 10, 0.01
    tree = explicit_tree([[x0, r + 2.0 * r * k] for k in range(n)], radius=r, young=Y, restitution=0.2,
                         density=RHO, poisson=NU, friction=0.0, gravity=(0.0, -G), walls=["floor"],
                         width=0.02, height=0.1, contact=_hooke())
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    m = _mass(r)
    e_ref = n * m * G * r
    for _ in range(100):
        w.step(int(round(0.01 / dt)))
        if sum(w.kinetic_energy()) < 1e-20 * e_ref:
            break
    assert sum(w.kinetic_energy()) < 1e-20 * e_ref, "the column did not come to rest"
    y = np.sort(w.state()["element_position"][:, 1])
    for k in range(1, n):
        delta = 2.0 * r - (y[n - k] - y[n - k - 1])
        assert delta == pytest.approx(k * m * G / K_N, rel=1e-6), f"contact {k} from the top"
    assert r - y[0] == pytest.approx(n * m * G / K_N, rel=1e-6), "the floor contact"


# ------------------------------------------------------------------ the law object and the preset
def test_law_numbers_follow_stiffness_stage_and_walls():
    """k_n = contact.stiffness; k_t = k_n 2 (1 - nu) / (2 - nu); a stage at Y / 4 quarters both; a wall
    of its own Young's modulus scales k_n by Y*_wall / Y*; beta is the unclipped exact one."""
    p = preset.from_tree({"material": {"young": Y, "poisson": NU, "restitution": 0.3},
                          "container": {"material": {"young": 4 * Y}},
                          "contact": _hooke(), "grains": [{"radius": R1}]}, "<test>")
    laws = contact_laws(p.material, p.container.material, p.contact, Y, 0.3)
    assert laws.model.name == "hooke" and laws.model.kernel == "hooke"
    assert laws.pair.stiffness == pytest.approx((K_N, K_N * 2 * (1 - NU) / (2 - NU)), rel=1e-12)
    assert laws.pair.engine == (*laws.pair.stiffness, physics.beta_of_restitution(0.3), p.material.friction)
    ratio = physics.effective_young(Y, NU, 4 * Y, NU) / physics.effective_young(Y, NU, Y, NU)
    assert laws.wall.stiffness[0] == pytest.approx(K_N * ratio, rel=1e-12)
    soft = contact_laws(p.material, p.container.material, p.contact, Y / 4, 0.3)
    assert soft.pair.stiffness == pytest.approx((K_N / 4, laws.pair.stiffness[1] / 4), rel=1e-12)
    hertz = contact_laws(p.material, p.container.material, preset.Contact(), Y, 0.3)
    assert hertz.pair.engine == (hertz.pair.y_eff, hertz.pair.g_eff, hertz.pair.beta, hertz.pair.mu)
    assert set(NORMAL_LAWS) == {"hertz", "hooke"} and preset.Contact().normal == "hertz"


@pytest.mark.parametrize("contact, key, words", [
    ({"normal": "hooke"}, "contact.stiffness", "needs the normal stiffness"),
    ({"stiffness": 1e4}, "contact.stiffness", "only with contact.normal: hooke"),
    ({**_hooke(), "damping": "kuwabara_kono"}, "contact.damping", "only with contact.normal: hertz"),
    ({"normal": "linear"}, "contact.normal", "hertz"),
    ({**_hooke(), "stiffness": -1.0}, "contact.stiffness", ""),
])
def test_bad_contact_keys_are_named(contact, key, words):
    with pytest.raises(PresetError) as err:
        preset.from_tree({"contact": contact, "grains": [{"radius": R1}]}, "<test>")
    assert key in str(err.value) and words in str(err.value)


def test_clipped_restitution_below_the_floor_is_named():
    with pytest.raises(PresetError, match=r"material\.restitution.*linear spring-dashpot"):
        preset.from_tree({"contact": _hooke(clip_tensile=True), "material": {"restitution": 0.1},
                          "grains": [{"radius": R1}]}, "<test>")


# ------------------------------------------------------------------ LAMMPS
def _lammps_pair(contact: dict, e: float = 0.3):
    p = preset.from_tree({"material": {"density": 2600.0, "young": 6.5e6, "poisson": 0.25, "restitution": e,
                                       "friction": 0.5}, "contact": contact, "grains": [{"radius": 2.5e-3}]}, "<test>")
    r = 2.5e-3
    m = 2600.0 * 4.0 / 3.0 * math.pi * r ** 3
    topo = SimpleNamespace(cluster_mass=np.array([m]), cluster_inertia=np.array([0.4 * m * r * r]),
                           element_radius=np.array([r]))
    return p, lammps_laws(p, topo, 0.01, 6.5e6, e)


def test_lammps_pair_lines_of_both_laws():
    """hertz: hertz/material E c nu, Mindlin 8 G*, c = P^-1(sqrt(5)|beta|); hooke: hooke k_n c with
    c = P^-1(2|beta|) and a linear_history k_t; both `damping tsuji`; xt the same ratio of dashpots."""
    p, (pair, wall) = _lammps_pair({})
    beta = physics.beta_of_restitution(0.3)
    c = lammps_tsuji_coefficient(math.sqrt(5.0) * abs(beta))
    g_star = physics.effective_shear(6.5e6, 0.25, 6.5e6, 0.25)
    assert pair.args("mindlin", False) == (f"hertz/material 6500000.0 {c!r} 0.25 tangential mindlin "
                                           f"{8 * g_star!r} {pair.xt!r} 0.5 damping tsuji")
    y_star = physics.effective_young(6.5e6, 0.25, 6.5e6, 0.25)
    assert wall.args("mindlin", True).startswith(f"hertz/material {2 * 0.75 * y_star!r} {c!r} 0.25 ")
    p, (pair, wall) = _lammps_pair(_hooke())
    c = lammps_tsuji_coefficient(2.0 * abs(beta))
    assert tsuji_polynomial(c) == pytest.approx(2.0 * abs(beta), rel=1e-9)
    k_t = K_N * 2 * 0.75 / 1.75
    xt = math.sqrt(k_t / K_N * 0.5 * (1 / (1 + 2.5)) / 0.5)   # m_t / m* of disks: 1 / (1 + m r^2 / I)
    assert pair.args("mindlin", False) == (f"hooke 10000.0 {c!r} tangential linear_history {pair.kt!r} "
                                           f"{pair.xt!r} 0.5 damping tsuji")
    assert pair.kt == pytest.approx(k_t, rel=1e-12) and pair.xt == pytest.approx(xt, rel=1e-12)
    assert wall.args("coulomb", True) == (f"hooke 10000.0 {c!r} tangential linear_nohistory {wall.xt!r} 0.5 "
                                          "damping tsuji limit_damping")
    assert normal_law(p.contact).lammps_comment("mindlin").startswith("# Contact: linear spring-dashpot")


LMP = shutil.which("lmp")

HEAD_ON = """\
units si
dimension 2
atom_style sphere
atom_modify map array
boundary f f p
comm_modify vel yes
region box block -0.02 0.02 -0.001 0.03 -0.005 0.005
create_box 1 box
create_atoms 1 single -0.003 0.01 0
create_atoms 1 single 0.003 0.01 0
create_atoms 1 single 0.012 0.0026 0
set atom * diameter 0.005
set atom * density 2600
velocity all set 0 0 0
set atom 1 vx 0.5
set atom 2 vx -0.5
set atom 3 vy -0.5
pair_style granular
pair_coeff * * {pair}
neighbor 0.001 bin
fix 1 all nve/sphere
fix 2 all enforce2d
fix floor all wall/gran granular {wall} yplane 0 NULL
timestep 2.5e-8
run 240000
print "PAIR $(vx[2]/0.5:%.6f) WALL $(vy[3]/0.5:%.6f)"
"""


@pytest.mark.skipif(LMP is None, reason="LAMMPS (lmp) is not on PATH")
@pytest.mark.parametrize("e, clip", [(0.3, False), (0.05, False), (0.5, True)])
def test_lammps_realises_the_hooke_restitution(tmp_path, e, clip):
    """The translated law, run by the real lmp on head-on disk-disk and disk-floor collisions,
    realises e to 0.1 % at ~1/8000 of the contact a step (m* of whole atoms: the disks' contact-point
    masses; LAMMPS's step error: e = 0.05 came out 0.04977 at 1e-7 s, 0.04997 at 2.5e-8 s)."""
    p, (pair, wall) = _lammps_pair(_hooke(stiffness=2.0e4, clip_tensile=clip), e)
    (tmp_path / "in.test").write_text(HEAD_ON.format(pair=pair.args("mindlin", clip), wall=wall.args("mindlin", clip)))
    done = subprocess.run([LMP, "-in", "in.test", "-log", "none", "-echo", "none"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "ERROR" not in done.stdout, done.stdout + done.stderr
    got = [float(v) for v in re.findall(r"^PAIR (\S+) WALL (\S+)$", done.stdout, re.M)[0]]
    assert got == pytest.approx([e, e], rel=1e-3)


def test_exported_scripts_carry_the_hooke_law(tmp_path):
    """in.packing.lammps and in.deck.lammps of a hooke run: `hooke k_n c` pair and wall lines (walls of
    the grains' material: the same k_n), the law named in the header, dt = t_c / steps_per_contact."""
    from test_export import config_only_run, deck_tree, make_final
    from workbench import rundir
    from workbench.exports import export_run
    e = 0.2
    c = lammps_damping_coefficient(e, contact=preset.Contact(normal="hooke", stiffness=K_N))
    assert c == lammps_tsuji_coefficient(2.0 * abs(physics.beta_of_restitution(e)))
    law = f"hooke 10000.0 {c!r} tangential linear_history "
    tree = {**deck_tree("pour"), "contact": _hooke(tangential="mindlin")}
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    make_final(run_dir / "final.npz")
    rundir.write_config(run_dir / "config.resolved.yaml", preset.from_tree(tree, "<test>"))
    script = next(p for p in export_run(run_dir, "lammps") if p.suffix == ".lammps").read_text()
    assert f"pair_coeff      * * {law}" in script and f"wall/gran granular {law}" in script
    assert "linear spring-dashpot `hooke k_n`" in script and "hertz/material" not in script
    assert "the contact time / timestep.steps_per_contact" in script
    deck = next(p for p in export_run(config_only_run(tmp_path / "deck", tree), "lammps-deck")
                if p.name == "in.deck.lammps").read_text()
    assert f"pair_coeff      * * {law}" in deck and f"wall/gran granular {law}" in deck
    assert "# Contact: linear spring-dashpot" in deck and "k_n,wall = 10000.0" in deck
    assert "c = P^-1(2|beta(e)|)" in deck and "sqrt(5)" not in deck


@pytest.mark.parametrize("kind", ["ica", "ica+saa"])
def test_ica_protocols_refuse_hooke(kind):
    """ICA sizes its coats as one ratio d_c / r of the column overlap (Hertz: delta ~ r); hooke's F / k_n
    is not proportional to r, so the ICA protocols' checks name contact.normal."""
    assert normal_law(preset.Contact(normal="hooke", stiffness=K_N)).overlap_per_radius(
        preset.Material(), 0.05, G, 6.5e10) is None
    p = preset.Material(density=2600.0, young=6.5e6, poisson=0.25)
    assert normal_law(preset.Contact()).overlap_per_radius(p, 0.05, G, 6.5e6) == \
        physics.column_overlap(1.0, 2600.0, 0.05, G, 6.5e6, 0.25)
    with pytest.raises(PresetError, match=r"contact\.normal.*ICA protocols.*contact\.normal: hertz"):
        preset.from_tree({"contact": _hooke(), "protocol": {"kind": kind}, "grains": [{"radius": R1}]}, "<test>")
