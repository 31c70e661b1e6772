import io
import math

import pytest
import torch

from hcrl_torchrl import LagrangeMultiplier, PIDLagrangeMultiplier


@pytest.mark.parametrize("activation", ["softplus", "projection"])
def test_rises_above_limit_and_falls_to_zero_below(activation):
    lam = LagrangeMultiplier(0.1, lr=0.05, activation=activation)
    values = [float(lam.update(cost_estimate=5.0, cost_limit=1.0)) for _ in range(50)]
    assert all(b > a for a, b in zip(values, values[1:]))  # strictly rising while the cost is above the limit
    for _ in range(2000):
        lam.update(cost_estimate=0.0, cost_limit=1.0)
    if activation == "projection":
        assert float(lam.value) == 0.0  # projected ascent reaches 0 exactly
    else:
        assert 0.0 < float(lam.value) < 1e-6  # softplus decays geometrically towards 0


def test_projection_is_the_papers_update():
    lam = LagrangeMultiplier(0.1, lr=0.01, activation="projection")
    assert float(lam.update(3.0, 1.0)) == pytest.approx(0.1 + 0.01 * 2.0)
    assert float(lam.update(-100.0, 0.0)) == 0.0


def test_softplus_steps_the_pre_activation():
    lam = LagrangeMultiplier(0.5, lr=1e-3)
    raw = lam.raw.clone()
    lam.update(2.0, 0.0)
    torch.testing.assert_close(lam.raw, raw + 1e-3 * 2.0)
    torch.testing.assert_close(lam.value, torch.nn.functional.softplus(raw + 2e-3))
    assert float(LagrangeMultiplier(0.5).value) == pytest.approx(0.5, rel=1e-6)


@pytest.mark.parametrize("cls", [LagrangeMultiplier, PIDLagrangeMultiplier])
def test_never_exceeds_max(cls):
    kwargs = dict(lr=10.0) if cls is LagrangeMultiplier else dict(kp=10.0, ki=10.0)
    lam = cls(0.1, max_value=2.0, **kwargs)
    for _ in range(100):
        assert float(lam.update(1e6, 0.0)) <= 2.0
    assert float(lam.value) == pytest.approx(2.0)


def test_pid_step_response():
    pid = PIDLagrangeMultiplier(0.0, kp=1.0, ki=0.1, kd=0.5)
    assert float(pid.update(0.0, 0.0)) == 0.0
    # step of the cost from 0 to 1: P jumps by kp * 1, D spikes by kd * 1, I starts ramping by ki
    assert float(pid.update(1.0, 0.0)) == pytest.approx(1.0 + 0.1 + 0.5)
    assert float(pid.update(1.0, 0.0)) == pytest.approx(1.0 + 0.2)  # D gone once the cost stops rising
    for k in range(3, 10):
        assert float(pid.update(1.0, 0.0)) == pytest.approx(1.0 + 0.1 * k)
    # cost drops below the limit: P negative, the integral unwinds but never below 0 (anti-windup)
    for _ in range(50):
        pid.update(-1.0, 0.0)
    assert float(pid.integral) == 0.0 and float(pid.value) == 0.0
    assert float(pid.update(0.5, 0.0)) == pytest.approx(0.5 + 0.05 + 0.5 * 1.5)


def test_pid_ema_smoothing():
    pid = PIDLagrangeMultiplier(0.0, kp=1.0, ki=0.0, kd=0.0, ema_p=0.5)
    assert float(pid.update(1.0)) == pytest.approx(0.5)
    assert float(pid.update(1.0)) == pytest.approx(0.75)


@pytest.mark.parametrize("cls", [LagrangeMultiplier, PIDLagrangeMultiplier])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nonfinite_cost_is_rejected_and_lambda_kept(cls, bad):
    lam = cls(0.3)
    lam.update(1.0)
    before = {k: v.clone() for k, v in lam.state_dict().items()}
    with pytest.raises(ValueError, match="cost_estimate must be finite"):
        lam.update(bad)
    assert all(torch.equal(before[k], v) for k, v in lam.state_dict().items())


@pytest.mark.parametrize("cls", [LagrangeMultiplier, PIDLagrangeMultiplier])
def test_batched_multipliers_and_state_dict(cls):
    lam = cls(0.2, shape=(4,))
    cost = torch.tensor([0.0, 1.0, 2.0, 3.0])
    for _ in range(5):
        lam.update(cost, cost_limit=1.0)
    v = lam.value
    assert v.shape == (4,) and v[0] <= v[1] <= v[2] <= v[3] and v[2] < v[3]
    assert list(lam.parameters()) == []  # no optimizer trains them
    buffer = io.BytesIO()
    torch.save(lam.state_dict(), buffer)
    buffer.seek(0)
    restored = cls(0.2, shape=(4,))
    restored.load_state_dict(torch.load(buffer))
    torch.testing.assert_close(restored.value, v)
    torch.testing.assert_close(restored.update(cost, 1.0), lam.update(cost, 1.0))
    with pytest.raises(ValueError, match=r"shape \(3,\), which does not broadcast"):
        lam.update(torch.zeros(3))


def test_bad_arguments():
    with pytest.raises(ValueError, match="cost_limit must be a finite number >= 0, got -1.0"):
        LagrangeMultiplier().update(1.0, cost_limit=-1.0)
    with pytest.raises(ValueError, match="lr must be a finite number > 0, got 0.0"):
        LagrangeMultiplier(lr=0.0)
    with pytest.raises(ValueError, match=r"initial_value must be a finite number in \[0, 20\], got 30.0"):
        LagrangeMultiplier(30.0)
    with pytest.raises(ValueError, match="activation must be one of"):
        LagrangeMultiplier(activation="relu")
    with pytest.raises(ValueError, match="initial_value must be > 0 with activation='softplus'"):
        LagrangeMultiplier(0.0)
    with pytest.raises(ValueError, match="kp must be a finite number >= 0, got -0.1"):
        PIDLagrangeMultiplier(kp=-0.1)
    with pytest.raises(TypeError, match="lr must be a finite number > 0, got '1e-3'"):
        LagrangeMultiplier(lr="1e-3")
    assert LagrangeMultiplier(0.0, activation="projection", max_value=math.inf).max_value == math.inf


def test_constant_multiplier_is_never_moved():
    from hcrl_torchrl import ConstantMultiplier

    lam = ConstantMultiplier(0.0)
    for cost in (100.0, 0.0, 5.0):
        assert float(lam.update(cost, cost_limit=1.0)) == 0.0
    with pytest.raises(ValueError, match="cost_estimate must be finite"):
        lam.update(float("nan"))
    assert set(lam.state_dict()) == {"lam"} and list(lam.parameters()) == []
