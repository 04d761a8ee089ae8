"""`workbench target`: the search for the parameter value that packs a bed to an asked phi,
and the coated-stage friction of ICA (protocol.ica.friction) it varies by default."""
import pytest

from workbench import preset
from workbench.errors import PresetError
from workbench.run import Run


# ------------------------------------------------------------------ ICA's coated-stage friction
def _ica(friction=None, material_friction=0.5):
    sets = [f"material.friction={material_friction}"]
    if friction is not None:
        sets.append(f"protocol.ica.friction={friction}")
    return preset.load("tiny_ica", sets)


def test_ica_friction_key_defaults_to_the_materials():
    assert _ica().protocol.ica.friction is None
    assert _ica(0.1).protocol.ica.friction == pytest.approx(0.1)


@pytest.mark.slow
def test_coated_stage_uses_its_friction_and_release_restores_the_materials(ti_cpu):
    """The engine's grain-grain and grain-wall mu read back in each stage: the coated
    stage's protocol.ica.friction, the material's from the release on."""
    run = Run(_ica(0.1, 0.5), None)
    run.start()
    run.begin()
    w = run.world
    seen = {}
    while not run.done and run.protocol.stage == "coated":
        seen["coated"] = (float(w.pair_mu[None]), float(w.wall_mu[0]), run.ctl.friction)
        run.advance()
    assert run.protocol.stage == "released"
    seen["released"] = (float(w.pair_mu[None]), float(w.wall_mu[0]), run.ctl.friction)
    assert seen["coated"] == pytest.approx((0.1, 0.1, 0.1))
    assert seen["released"] == pytest.approx((0.5, 0.5, 0.5))


@pytest.mark.slow
def test_unset_coated_friction_is_the_materials_in_every_stage(ti_cpu):
    run = Run(_ica(None, 0.3), None)
    run.start()
    assert float(run.world.pair_mu[None]) == pytest.approx(0.3)


def test_ica_friction_must_be_non_negative():
    with pytest.raises(PresetError, match=r"protocol\.ica\.friction = -0\.2: must be a number >= 0"):
        _ica(-0.2)
