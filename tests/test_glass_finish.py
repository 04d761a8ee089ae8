"""The packed criterion's window in the bed's own elastic time (stop.packed.window_periods).

The bed's fundamental vertical elastic period T is the Rayleigh estimate for a column of Hertz
contacts under its own weight, T = 2 pi sqrt(D (delta_max / r) / (6.5 g)) (delta_max the
column overlap at the bed's foot, ICA paper Eq. (6)-(7) corrected). Oracles: the lowest
eigenfrequency of a chain of N grains on linearised Hertz springs (NumPy), which the Rayleigh
estimate bounds from above in frequency; the scaling laws that follow from Hertz (delta ∝
Y^(-2/3) D^(2/3): T ∝ Y^(-1/3) D^(5/6)); a run whose periods make the window it had in seconds
steps through the very same time series.
"""
import math

import numpy as np
import pytest

from helpers import run_to_files
from workbench import physics, preset
from workbench.errors import PresetError
from workbench.measure import bed_period, packed_window
from workbench.plots import TEXT_COLUMNS

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
G = 9.81


def _chain_period(n: int, m: float = 1e-4, k_hertz: float = 1e9, r: float = 2e-3):
    """(T of the chain's lowest mode, T of bed_period) for n like grains stacked on a floor, each
    contact j from the top carrying j m g on the Hertz law F = K delta^(3/2)."""
    load = np.arange(1, n + 1) * m * G
    delta = (load / k_hertz) ** (2.0 / 3.0)
    k = 1.5 * load / delta                      # dF/d delta at the static load
    stiff = np.zeros((n, n))
    for i in range(n):                          # contact i lies under grain i (n - 1: the floor)
        stiff[i, i] += k[i]
        if i + 1 < n:
            stiff[i + 1, i + 1] += k[i]
            stiff[i, i + 1] -= k[i]
            stiff[i + 1, i] -= k[i]
    omega = math.sqrt(np.linalg.eigvalsh(stiff / m)[0])
    return 2.0 * math.pi / omega, bed_period(2.0 * r * n, delta[-1] / r, G)


@pytest.mark.parametrize("n", [40, 80, 160])
def test_bed_period_is_the_hertz_columns_lowest_mode(n):
    exact, estimate = _chain_period(n)
    assert estimate <= exact                     # Rayleigh's quotient bounds omega from above
    assert estimate == pytest.approx(exact, rel=0.02)


def _tree(**packed):
    return {"material": {"density": 2600, "young": 6.5e10, "poisson": 0.25, "restitution": 0.2},
            "grains": [{"radius": 0.002, "count": 10}], "stop": {"packed": packed}}


def test_window_periods_is_that_many_bed_periods_of_the_real_material():
    p = preset.from_tree(_tree(window_periods=3.0))
    depth = 0.15
    ratio = physics.column_overlap(1.0, 2600, depth, G, 6.5e10, 0.25)
    assert packed_window(p, depth) == pytest.approx(3.0 * 2.0 * math.pi * math.sqrt(depth * ratio / (6.5 * G)),
                                                    rel=1e-12)
    # glass, 0.15 m deep: about 2 ms a period, against the soft coated bed's 42 ms (Y / 1e4)
    assert packed_window(p, depth) / 3.0 == pytest.approx(1.92e-3, rel=0.01)


def test_window_periods_scales_as_young_to_minus_one_third_and_depth_to_five_sixths():
    stiff, soft = (preset.from_tree({**_tree(window_periods=2.0), "material": {
        "density": 2600, "young": y, "poisson": 0.25, "restitution": 0.2}}) for y in (6.5e10, 6.5e7))
    assert packed_window(soft, 0.1) / packed_window(stiff, 0.1) == pytest.approx(10.0, rel=1e-12)
    assert packed_window(stiff, 0.64) / packed_window(stiff, 0.01) == pytest.approx(32.0, rel=1e-12)


def test_without_window_periods_the_window_is_stop_packed_window():
    p = preset.from_tree(_tree(window=0.07))
    assert packed_window(p, 0.15) == 0.07


@pytest.mark.parametrize("packed, key, words", [
    ({"window_periods": -1.0}, "stop.packed.window_periods", "positive"),
    ({"window_periods": 2.0, "window": 0.05}, "stop.packed.window", "window_periods"),
])
def test_window_periods_misuse_is_one_line_naming_the_key(packed, key, words):
    with pytest.raises(PresetError) as e:
        preset.from_tree(_tree(**packed))
    msg = str(e.value)
    assert key in msg and words in msg and "\n" not in msg


def test_window_periods_needs_a_law_whose_overlap_is_a_ratio_of_r():
    tree = {**_tree(window_periods=2.0), "contact": {"normal": "hooke", "stiffness": 1e5}}
    with pytest.raises(PresetError) as e:
        preset.from_tree(tree)
    assert "stop.packed.window_periods" in str(e.value) and "hertz" in str(e.value)
    assert "\n" not in str(e.value)


def test_a_window_in_periods_equal_to_the_seconds_one_runs_the_same_bed(tmp_path):
    """tiny_ica with window_periods making exactly its 0.1 s window: the same time series, bit
    for bit, and the same packed time (the option changes the window and nothing else)."""
    src = str(ROOT / "presets" / "tiny_ica.yaml")
    assert preset.load(src).stop.packed.window == 0.1
    plain = run_to_files(tmp_path / "plain", src)
    one = packed_window(preset.load(src, ["stop.packed.window_periods=1"]), plain.summary["bed_depth"])
    periods = run_to_files(tmp_path / "periods", src, [f"stop.packed.window_periods={0.1 / one!r}"])
    assert len(plain.rows) == len(periods.rows) > 10
    for name in plain.rows[0]:
        if name == "wall_s":
            continue
        if name in TEXT_COLUMNS:
            assert plain.col(name).tolist() == periods.col(name).tolist()
        else:
            assert np.array_equal(plain.col(name), periods.col(name), equal_nan=True), name
    assert plain.summary["time_to_packed_s"] == periods.summary["time_to_packed_s"] is not None


def test_the_ica_finishing_stage_ends_on_stop_packeds_window_in_periods():
    """protocol.ica.finish's damped stage ends on stop.packed's criterion: its window in bed periods too."""
    from workbench.bed import build_bed
    from workbench.protocols import make_protocol
    tree = {**_tree(window_periods=2.0), "protocol": {"kind": "ica", "ica": {"young": 6.5e6, "finish": {
        "damping": 0.2}}}, "container": {"width": 0.05, "height": 0.1}}
    p = preset.from_tree(tree)
    proto = make_protocol(p)
    proto.prepare(build_bed(p, proto.clearance_ratio))
    finishing = {st.name: st for st in proto.plan}["finishing"]
    ratio = physics.column_overlap(1.0, 2600, proto.depth, G, 6.5e10, 0.25)   # the real Y, not the coated
    assert finishing.end.settled.window == pytest.approx(2.0 * bed_period(proto.depth, ratio, G), rel=1e-12)
    assert finishing.end.settled.window < 0.01


# ------------------------------------------------------------------ protocol.ica.stiffen_time
SOFT = ["protocol.ica.young=6.5e5", "stop.max_time=1.5"]


@pytest.fixture(scope="module")
def stiffened(tmp_path_factory):
    """tiny_ica softened 10 x in its coated stage, then stiffened over 0.05 s."""
    return run_to_files(tmp_path_factory.mktemp("stiffen") / "run", str(ROOT / "presets" / "tiny_ica.yaml"),
                        SOFT + ["protocol.ica.stiffen_time=0.05"])


def test_stiffen_time_ramps_young_in_log_and_the_coats_follow_delta_max(stiffened):
    """In the ramp, Y(t) = Y0 (Y / Y0)^((t - t_r) / T) and the coat d_c = coat_factor x delta_max(Y):
    Hertz, so the coat is the full one times (Y / Y0)^(-2/3); then real Y and no coats."""
    f = stiffened
    stage, t, young, coat = f.col("stage"), f.col("t"), f.col("young"), f.col("coat_max")
    ramp = stage == "shrinking"
    assert ramp.sum() >= 3, "the 0.05 s ramp spans measurements"
    t_r = f.summary["stage_times_s"]["shrinking"]
    y0, y1, full = 6.5e5, 6.5e6, coat[stage == "coated"][-1]
    want = y0 * (y1 / y0) ** ((t[ramp] - t_r) / 0.05)
    assert young[ramp] == pytest.approx(want, rel=1e-9)
    assert coat[ramp] == pytest.approx(full * (young[ramp] / y0) ** (-2.0 / 3.0), rel=1e-9)
    t_off = f.summary["stage_times_s"]["released"]      # at the end of the chunk (200 steps) the ramp ends in
    assert t_r + 0.05 - 1e-12 <= t_off <= t_r + 0.05 + 200 * f.col("dt")[ramp].max()
    after = stage == "released"
    assert np.all(young[after] == y1) and np.all(coat[after] == 0.0)
    assert np.all(f.col("restitution")[after] == 0.2) and np.all(f.col("restitution")[ramp] == 0.02)


@pytest.mark.parametrize("sets, words", [
    (["protocol.ica.stiffen_time=0.05"], "protocol.ica.young"),
    (["protocol.ica.young=6.5e9", "protocol.ica.stiffen_time=0.05"], "below it"),
    (["protocol.ica.young=6.5e4", "protocol.ica.stiffen_time=0.05", "protocol.ica.removal=shrink"],
     "removal"),
    (["protocol.ica.young=6.5e4", "protocol.ica.stiffen_time=-1"], "positive"),
])
def test_stiffen_time_misuse_is_one_line_naming_the_key(sets, words):
    with pytest.raises(PresetError) as e:
        preset.load(str(ROOT / "presets" / "tiny_ica.yaml"), sets)
    msg = str(e.value)
    assert "protocol.ica" in msg and words in msg and "\n" not in msg


def _overlaps(final: dict) -> np.ndarray:
    """(r_i + r_j - l) / min(r_i, r_j) of every grain-grain contact of final.npz's arrays."""
    pairs, pos, r = final["contact_pairs"], final["element_position"], final["element_radius"]
    pairs = pairs[pairs[:, 1] >= 0]
    i, j = pairs[:, 0], pairs[:, 1]
    return (r[i] + r[j] - np.hypot(*(pos[i] - pos[j]).T)) / np.minimum(r[i], r[j])


def test_stiffen_time_packs_the_bed_the_instant_release_packs(stiffened, tmp_path):
    """The same softened tiny_ica released at once (the paper) and through the ramp: both packed, the
    same phi within 0.005 and the same overlap distribution at the real stiffness (mean and max
    within 25 %)."""
    plain = run_to_files(tmp_path / "plain", str(ROOT / "presets" / "tiny_ica.yaml"), SOFT)
    assert plain.summary["packed"] and stiffened.summary["packed"]
    assert stiffened.summary["packing_fraction"] == pytest.approx(plain.summary["packing_fraction"], abs=0.005)
    a, b = _overlaps(plain.final), _overlaps(stiffened.final)
    assert np.mean(b) == pytest.approx(np.mean(a), rel=0.25) and np.max(b) == pytest.approx(np.max(a), rel=0.25)


def test_stiffen_damping_damps_the_ramp_only():
    """Cundall's local damping in stiffen_time's ramp, none in the real-stiffness stage the bed packs in."""
    from workbench.bed import build_bed
    from workbench.protocols import make_protocol
    p = preset.load(str(ROOT / "presets" / "tiny_ica.yaml"),
                    SOFT + ["protocol.ica.stiffen_time=0.05", "protocol.ica.stiffen_damping=0.4"])
    proto = make_protocol(p)
    proto.prepare(build_bed(p, proto.clearance_ratio))
    assert [(st.name, st.local_damping, st.final) for st in proto.plan] == [
        ("coated", 0.0, False), ("shrinking", 0.4, False), ("released", 0.0, True)]
    with pytest.raises(PresetError) as e:
        preset.load(str(ROOT / "presets" / "tiny_ica.yaml"), SOFT + ["protocol.ica.stiffen_damping=0.4"])
    assert "protocol.ica.stiffen_damping" in str(e.value) and "stiffen_time" in str(e.value)
    assert "\n" not in str(e.value)
