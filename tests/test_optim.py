"""HarmonicGradientOptimizerWrapper: steps equal hand-made harmonic steps; Optimizer protocol; edge cases."""

import copy
import gc
import io
import weakref
import warnings

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from hcrl_torchrl import HarmonicGradientOptimizerWrapper, adaptive_rho, harmonic_backward, harmonic_gradient


class Model(nn.Module):
    """A shared trunk reached by both losses, a reward-only head, a cost-only head and an unused layer."""

    def __init__(self):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(4, 8), nn.GELU(), nn.Linear(8, 8))
        self.reward_head = nn.Linear(8, 1)
        self.cost_head = nn.Linear(8, 1)
        self.unused = nn.Linear(3, 3)

    def losses(self, x, lam=0.7):
        z = self.trunk(x)
        return TensorDict(
            loss_actor=(self.reward_head(z) ** 2).mean() + z.mean(),
            loss_actor_cost=(self.cost_head(z) - 1).abs().mean() - z.mean(),
            lagrange=torch.tensor(lam),
        )


def make(seed=0):
    torch.manual_seed(seed)
    return Model(), torch.randn(16, 4)


def expected_grads(model, x, lam=0.7, rho0=0.9, adaptive=True):
    """Harmonic step built by hand from flat per-objective gradients (the paper's Alg. 1)."""
    td = model.losses(x, lam)
    trunk = list(model.trunk.parameters())
    g_r = torch.autograd.grad(td["loss_actor"], trunk + list(model.reward_head.parameters()), retain_graph=True)
    g_c = torch.autograd.grad(td["loss_actor_cost"], trunk + list(model.cost_head.parameters()))
    n = len(trunk)
    flat_r = torch.cat([g.reshape(-1) for g in g_r[:n]])
    flat_c = torch.cat([g.reshape(-1) for g in g_c[:n]])
    rho = adaptive_rho(flat_r, flat_c, rho0) if adaptive else rho0
    h = harmonic_gradient(flat_r, flat_c, lam, rho)
    grads = {}
    for p, chunk in zip(trunk, h.split([p.numel() for p in trunk])):
        grads[p] = chunk.view_as(p)
    for p, g in zip(model.reward_head.parameters(), g_r[n:]):
        grads[p] = g
    for p, g in zip(model.cost_head.parameters(), g_c[n:]):
        grads[p] = lam * g
    return grads


@pytest.mark.parametrize("backward", ["auto", "batched", "sequential"])
@pytest.mark.parametrize("adaptive", [True, False])
def test_sgd_step_equals_hand_made(backward, adaptive):
    model, x = make()
    ref = copy.deepcopy(model)
    grads = expected_grads(ref, x, adaptive=adaptive)
    opt = HarmonicGradientOptimizerWrapper(
        torch.optim.SGD(model.parameters(), lr=0.1), backward=backward, adaptive_rho=adaptive
    )
    opt.step(model.losses(x))
    for (name, p), p_ref in zip(model.named_parameters(), ref.parameters()):
        if name.startswith("unused"):
            assert p.grad is None and torch.equal(p, p_ref)
            continue
        torch.testing.assert_close(p.grad, grads[p_ref], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(p, p_ref - 0.1 * grads[p_ref], rtol=1e-5, atol=1e-6)


def test_adam_steps_equal_hand_made():
    model, x = make(1)
    ref = copy.deepcopy(model)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(model.parameters(), lr=1e-2))
    ref_opt = torch.optim.Adam(ref.parameters(), lr=1e-2)
    for _ in range(3):
        grads = expected_grads(ref, x)
        for p in ref.parameters():
            p.grad = grads.get(p)
        ref_opt.step()
        opt.zero_grad()  # the harmonic gradient is added to .grad: the caller zeroes, as with any optimizer
        opt.step(model.losses(x))
    for p, p_ref in zip(model.parameters(), ref.parameters()):
        torch.testing.assert_close(p, p_ref, rtol=1e-5, atol=1e-6)


def test_mixed_param_groups_and_untouched_grads():
    model, x = make(2)
    ref = copy.deepcopy(model)
    grads = expected_grads(ref, x)
    marker = torch.full_like(model.unused.weight, 3.0)
    model.unused.weight.grad = marker.clone()  # e.g. left there by another loss: must survive the step
    groups = [
        {"params": list(model.trunk.parameters()), "lr": 0.1},
        {"params": list(model.reward_head.parameters()) + list(model.cost_head.parameters()), "lr": 0.01},
        {"params": list(model.unused.parameters()), "lr": 1.0},
    ]
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(groups))
    opt.step(model.losses(x))
    for (name, p), p_ref in zip(model.named_parameters(), ref.parameters()):
        if name == "unused.weight":
            assert torch.equal(p.grad, marker)
            torch.testing.assert_close(p, p_ref - 1.0 * marker)
        elif name == "unused.bias":
            assert p.grad is None and torch.equal(p, p_ref)
        else:
            lr = 0.1 if name.startswith("trunk") else 0.01
            torch.testing.assert_close(p, p_ref - lr * grads[p_ref], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("call", ["backward", "step"])
def test_existing_grads_survive_additively(call):
    """h is added to .grad (autograd's semantics): a gradient put there before, e.g. by another loss's
    backward, is part of the step."""
    model, x = make(3)
    ref = copy.deepcopy(model)
    grads = expected_grads(ref, x)
    before = {p: torch.randn_like(p) for p in model.trunk.parameters()}
    for p in model.trunk.parameters():
        p.grad = before[p].clone()
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.trunk.parameters(), lr=0.1))
    start = [p.detach().clone() for p in model.trunk.parameters()]
    assert getattr(opt, call)(model.losses(x)) is not False
    for p, p0, p_ref in zip(model.trunk.parameters(), start, ref.trunk.parameters()):
        torch.testing.assert_close(p.grad, before[p] + grads[p_ref], rtol=1e-5, atol=1e-6)
        moved = p0 - 0.1 * (before[p] + grads[p_ref]) if call == "step" else p0
        torch.testing.assert_close(p.detach(), moved, rtol=1e-5, atol=1e-6)


def test_backward_then_step_equals_step():
    model, x = make(3)
    twin = copy.deepcopy(model)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(model.parameters(), lr=1e-2))
    opt_twin = HarmonicGradientOptimizerWrapper(torch.optim.Adam(twin.parameters(), lr=1e-2))
    for _ in range(3):
        opt.zero_grad()
        opt.backward(model.losses(x))
        opt.step()
        opt_twin.zero_grad()
        opt_twin.step(twin.losses(x))
    for p, q in zip(model.parameters(), twin.parameters()):
        assert torch.equal(p, q)


def test_list_keys_are_summed():
    """reward_key=[a, b] harmonises the gradient of a + b (e.g. PPO's objective plus its entropy bonus)."""
    model, x = make(6)
    ref = copy.deepcopy(model)
    td = model.losses(x)
    extra = model.trunk(x).pow(2).mean()  # a second reward-side term reaching the trunk
    td["loss_extra"] = extra
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1),
                                           reward_key=["loss_actor", "loss_extra"])
    opt.backward(td)
    td_ref = ref.losses(x)
    summed = TensorDict(loss_actor=td_ref["loss_actor"] + ref.trunk(x).pow(2).mean(),
                        loss_actor_cost=td_ref["loss_actor_cost"], lagrange=td_ref["lagrange"])
    opt_ref = HarmonicGradientOptimizerWrapper(torch.optim.SGD(ref.parameters(), lr=0.1))
    opt_ref.backward(summed)
    for p, q in zip(model.parameters(), ref.parameters()):
        if q.grad is None:
            assert p.grad is None
        else:
            torch.testing.assert_close(p.grad, q.grad, rtol=1e-6, atol=1e-7)
    with pytest.raises(KeyError, match="loss_missing"):
        HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1),
                                         cost_key=["loss_actor_cost", "loss_missing"]).backward(model.losses(x))
    with pytest.raises(ValueError, match="non-empty list"):
        HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), reward_key=[])


def test_stepping_another_optimizer_first_says_which_order_to_use():
    """The documented trap: a critic step between the loss and the harmonic backward modifies, in place,
    weights the actor's graph saved. The error names the order that works."""
    torch.manual_seed(0)
    critic, actor = nn.Linear(3, 1), nn.Linear(4, 3)
    x = torch.randn(8, 4)
    a = torch.tanh(actor(x))
    q = critic(a)
    td = TensorDict(loss_actor=-q.mean(), loss_actor_cost=a.pow(2).mean(), lagrange=torch.tensor(0.5),
                    loss_qvalue=(critic(a.detach()) - 1).pow(2).mean())
    critic_opt = torch.optim.SGD(critic.parameters(), lr=0.1)
    harmonic = HarmonicGradientOptimizerWrapper(torch.optim.SGD(actor.parameters(), lr=0.1))
    td["loss_qvalue"].backward(retain_graph=True)
    critic_opt.step()
    with pytest.raises(RuntimeError, match="before stepping any optimizer"):
        harmonic.backward(td)
    assert all(p.grad is None for p in actor.parameters())


def test_frozen_parameters_are_skipped():
    model, x = make(4)
    model.reward_head.weight.requires_grad_(False)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1))
    before = model.reward_head.weight.clone()
    opt.step(model.losses(x))
    assert model.reward_head.weight.grad is None and torch.equal(model.reward_head.weight, before)


def test_optimizer_protocol_state_dict_and_scheduler():
    model, x = make(5)
    inner = torch.optim.Adam(model.parameters(), lr=1e-2)
    opt = HarmonicGradientOptimizerWrapper(inner)
    assert isinstance(opt, torch.optim.Optimizer)
    assert opt.param_groups is inner.param_groups and opt.state is inner.state
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=0.5)
    opt.step(model.losses(x))
    sched.step()
    assert inner.param_groups[0]["lr"] == pytest.approx(5e-3)
    # state dict round trip: a restored copy takes identical further steps
    clone = copy.deepcopy(model)
    opt2 = HarmonicGradientOptimizerWrapper(torch.optim.Adam(clone.parameters(), lr=1.0))
    buffer = io.BytesIO()  # a checkpoint round trip (Adam shares its 'step' tensors with a live state_dict)
    torch.save(opt.state_dict(), buffer)
    buffer.seek(0)
    opt2.load_state_dict(torch.load(buffer))
    assert opt2.param_groups[0]["lr"] == pytest.approx(5e-3)
    assert opt.state_dict()["state"].keys() == inner.state_dict()["state"].keys()
    opt.zero_grad()  # the clone starts without .grad; the step adds to .grad
    opt.step(model.losses(x))
    opt2.step(clone.losses(x))
    for p, q in zip(model.parameters(), clone.parameters()):
        torch.testing.assert_close(p, q)
    opt.zero_grad()
    assert all(p.grad is None for p in model.parameters())


def saved_tensor_refs(fn):
    """Run fn while recording weak references to everything autograd saves for the backward."""

    class Holder:
        def __init__(self, tensor):
            self.tensor = tensor

    refs = []

    def pack(tensor):
        holder = Holder(tensor)
        refs.append(weakref.ref(holder))
        return holder

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda holder: holder.tensor):
        out = fn()
    return out, refs


@pytest.mark.parametrize("backward", ["auto", "batched", "sequential"])
def test_no_graph_retained_after_step(backward):
    model, x = make(6)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), backward=backward)
    opt.step(model.losses(x))  # the first step may probe the batched backward
    td, refs = saved_tensor_refs(lambda: model.losses(x))
    assert refs and any(r() is not None for r in refs)
    opt.step(td)
    gc.collect()
    assert all(r() is None for r in refs), "the step left saved tensors of the losses' graph alive"


def test_two_forwards_disjoint_graphs():
    """Losses from two separate forwards (PPO's reward and cost surrogates): the same step as from a shared
    forward, and each graph freed by its own backward."""
    model, x = make(6)
    ref = copy.deepcopy(model)
    grads = expected_grads(ref, x)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), backward="sequential")

    def two_forwards():
        first, second = model.losses(x), model.losses(x)
        return TensorDict(loss_actor=first["loss_actor"], loss_actor_cost=second["loss_actor_cost"],
                          lagrange=first["lagrange"])

    td, refs = saved_tensor_refs(two_forwards)
    opt.backward(td)
    gc.collect()
    assert refs and all(r() is None for r in refs), "a backward left saved tensors of its graph alive"
    for (name, p), p_ref in zip(model.named_parameters(), ref.parameters()):
        if not name.startswith("unused"):
            torch.testing.assert_close(p.grad, grads[p_ref], rtol=1e-5, atol=1e-6)


def test_last_stats():
    model, x = make(6)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1))
    opt.step(model.losses(x))
    stats = opt.last_stats
    assert set(stats) == {"alpha", "cos", "rho", "norm_ratio", "dot_r", "dot_c", "finite"}
    assert all(isinstance(v, torch.Tensor) and not v.requires_grad for v in stats.values())
    assert 0 <= float(stats["rho"]) < 0.9 and bool(stats["finite"])
    assert float(stats["rho"]) == pytest.approx(0.9 * ((1 - float(stats["cos"])) / 2) ** 0.5)


class NoVmap(torch.autograd.Function):
    """A custom op without vmap support: the batched backward cannot run through it."""

    @staticmethod
    def forward(ctx, x):
        ctx.save_for_backward(x)
        return x * 2

    @staticmethod
    def backward(ctx, grad):
        (x,) = ctx.saved_tensors
        return grad * 2 + 0 * grad.sum().item() * x.sum()  # .item() on the batched grad breaks vmap


def test_falls_back_to_sequential_backward():
    model, x = make(7)
    ref = copy.deepcopy(model)
    grads = expected_grads(ref, x)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), backward="batched")
    td = model.losses(x)
    td["loss_actor"] = NoVmap.apply(td["loss_actor"]) / 2  # same value and gradient
    with pytest.warns(UserWarning, match="batched backward failed"):
        opt.step(td)
    assert opt.gradients.batched is False
    for p, p_ref in zip(model.trunk.parameters(), ref.trunk.parameters()):
        torch.testing.assert_close(p.grad, grads[p_ref], rtol=1e-5, atol=1e-6)


def test_grad_scaler_gives_the_unscaled_step():
    model, x = make(8)
    ref = copy.deepcopy(model)
    grads = expected_grads(ref, x)
    scaler = torch.amp.GradScaler("cpu", init_scale=2.0**12)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1))
    opt.step(model.losses(x), grad_scaler=scaler)
    scaler.update()
    for p, p_ref in zip(model.trunk.parameters(), ref.trunk.parameters()):
        torch.testing.assert_close(p, p_ref - 0.1 * grads[p_ref], rtol=1e-5, atol=1e-6)


def nan_losses(model, x):
    td = model.losses(x)
    td["loss_actor_cost"] = td["loss_actor_cost"] * torch.tensor(float("nan"))
    return td


def test_nonfinite_raises_before_writing():
    model, x = make(9)
    before = [p.clone() for p in model.parameters()]
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1))
    with pytest.raises(FloatingPointError, match="non-finite value of the cost loss 'loss_actor_cost' \\(nan\\)"):
        opt.step(nan_losses(model, x))
    assert all(p.grad is None for p in model.parameters())
    assert all(torch.equal(p, b) for p, b in zip(model.parameters(), before))


def test_nonfinite_gradient_is_named():
    model, x = make(9)
    td = model.losses(x)
    td["loss_actor"] = td["loss_actor"] + 0 * torch.sqrt(-model.reward_head.bias.abs().sum() - 1)  # nan grad
    td["loss_actor"] = torch.nan_to_num(td["loss_actor"])  # finite value, non-finite gradient
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), backward="sequential")
    with pytest.raises(FloatingPointError, match="non-finite gradient of the reward loss 'loss_actor'; no .grad"):
        opt.step(td)


def test_nonfinite_skip_policy():
    model, x = make(9)
    before = [p.clone() for p in model.parameters()]
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), nonfinite="skip")
    assert opt.step(nan_losses(model, x)) is None
    assert opt.skipped_steps == 1 and not bool(opt.last_stats["finite"])
    assert all(torch.equal(p, b) for p, b in zip(model.parameters(), before))
    opt.step(model.losses(x))
    assert not torch.equal(next(model.parameters()), before[0])


def test_grad_scaler_skips_nonfinite_step():
    model, x = make(9)
    before = [p.clone() for p in model.parameters()]
    scaler = torch.amp.GradScaler("cpu", init_scale=2.0**4)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1))
    opt.step(nan_losses(model, x), grad_scaler=scaler)
    scaler.update()
    assert scaler.get_scale() == 2.0**3  # the scaler saw the inf and backed off
    assert all(torch.equal(p, b) for p, b in zip(model.parameters(), before))


def test_mapping_input_and_custom_keys():
    model, x = make(10)
    td = model.losses(x)
    losses = {"loss_objective": td["loss_actor"], "loss_objective_cost": td["loss_actor_cost"], "lam": td["lagrange"]}
    opt = HarmonicGradientOptimizerWrapper(
        torch.optim.SGD(model.parameters(), lr=0.1),
        reward_key="loss_objective", cost_key="loss_objective_cost", multiplier_key="lam",
    )
    opt.step(losses)
    assert model.trunk[0].weight.grad is not None
    assert "loss_objective" in repr(opt)


def test_bad_arguments():
    model, x = make(11)
    inner = torch.optim.SGD(model.parameters(), lr=0.1)
    with pytest.raises(ValueError, match=r"rho0 must be in \[0, 1\), got 1.0"):
        HarmonicGradientOptimizerWrapper(inner, rho0=1.0)
    with pytest.raises(TypeError, match="adaptive_rho must be true or false, got 'false'"):
        HarmonicGradientOptimizerWrapper(inner, adaptive_rho="false")
    with pytest.raises(ValueError, match="nonfinite must be one of"):
        HarmonicGradientOptimizerWrapper(inner, nonfinite="ignore")
    with pytest.raises(TypeError, match="must be a torch.optim.Optimizer"):
        HarmonicGradientOptimizerWrapper(model)
    opt = HarmonicGradientOptimizerWrapper(inner)
    with pytest.raises(TypeError, match="does not take a closure"):
        opt.step(closure=lambda: model.losses(x)["loss_actor"])
    with pytest.raises(TypeError, match="does not take a closure"):
        opt.step(lambda: model.losses(x)["loss_actor"])
    td = model.losses(x)
    with pytest.raises(KeyError, match="cost loss key 'actor_cost' is not in the loss mapping"):
        opt.step(td.exclude("loss_actor_cost"))
    td = model.losses(x, lam=-1.0)
    with pytest.raises(ValueError, match="multiplier 'lagrange' must be >= 0, got -1.0"):
        opt.step(td)
    td = model.losses(x)
    td["loss_actor"] = td["loss_actor"].detach()
    with pytest.raises(ValueError, match="reward loss 'loss_actor' does not require grad"):
        opt.step(td)


def test_last_stats_cleared_when_nothing_is_shared():
    model, x = make(12)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1))
    opt.step(model.losses(x))
    assert opt.last_stats
    z = model.trunk(x).detach()
    opt.step({"loss_actor": model.reward_head(z).mean(), "loss_actor_cost": model.cost_head(z).mean(),
              "lagrange": torch.tensor(0.5)})  # the heads are disjoint: no harmonised parameter
    assert opt.last_stats == {}


@pytest.mark.parametrize("have_grad", [False, True])
def test_combination_with_device_scalar_weights_equals_host_weights(have_grad, monkeypatch):
    """The write of h = w_r g_r + w_c g_c into .grad: the accelerator path (0-d tensor weights, no host read,
    forced here on CPU tensors) gives what the CPU path (Python-float weights) gives, setting or adding."""
    from hcrl_torchrl import backward as optim_module

    gen = torch.Generator().manual_seed(3)
    shapes = [(5, 3), (5,), (2, 5)]
    grads_r = [torch.randn(s, generator=gen) for s in shapes]
    grads_c = [torch.randn(s, generator=gen) for s in shapes]
    w_r, w_c = torch.tensor(1.25, dtype=torch.float64), torch.tensor(0.375, dtype=torch.float64)
    expected = [(1.0 if have_grad else 0.0) + 1.25 * a + 0.375 * b for a, b in zip(grads_r, grads_c)]
    host_weights = optim_module.combination_weights
    added = optim_module._foreach_add_scaled
    seen = []

    def recording(into, xs, w):
        seen.append(type(w))
        added(into, xs, w)

    monkeypatch.setattr(optim_module, "_foreach_add_scaled", recording)
    for device_path in (False, True):
        if device_path:
            monkeypatch.setattr(optim_module, "combination_weights", lambda a, b, dtype: (a.to(dtype), b.to(dtype)))
        else:
            assert isinstance(host_weights(w_r, w_c, torch.float32)[0], float)
        seen.clear()
        params = [torch.zeros(s, requires_grad=True) for s in shapes]
        if have_grad:
            for p in params:
                p.grad = torch.ones_like(p)
        # fresh gradient buffers each time: the combination may be written into g_r's own buffer
        optim_module._add_combination(params, [g.clone() for g in grads_r], grads_c, w_r, w_c, in_place=True)
        assert seen and all(t is (torch.Tensor if device_path else float) for t in seen)  # the path under test ran
        for p, ref in zip(params, expected):
            torch.testing.assert_close(p.grad, ref)


def test_combination_is_written_into_owned_gradient_buffers_only():
    """``.grad = h`` reuses g_r's buffer when it is this step's own (``in_place``: the step's gradients share no
    memory) and dense over its whole buffer; a batched backward's row (its buffer holds every objective's
    gradient) or an expanded gradient is left as it was and h gets a buffer of its own, as does everything when
    the gradients overlap."""
    from hcrl_torchrl import backward as optim_module

    w_r, w_c = torch.tensor(2.0, dtype=torch.float64), torch.tensor(0.5, dtype=torch.float64)
    owned, transposed = torch.tensor([1.0, 2.0]), torch.tensor([[1.0], [2.0]]).t().t()
    batched = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    expanded = torch.tensor(1.0).expand(2)
    g_c = [torch.tensor([10.0, 20.0]), torch.tensor([[10.0], [20.0]])] + [torch.tensor([10.0, 20.0])] * 2
    disjoint = lambda grads: optim_module._disjoint([None] * len(grads), [grads])  # noqa: E731 (one objective's row)
    assert disjoint([owned, transposed, batched[0], batched[1], *g_c[:2]])
    assert not disjoint(g_c) and not disjoint([batched, batched[1]])
    params = [torch.zeros(2, requires_grad=True), torch.zeros(2, 1, requires_grad=True)]
    params += [torch.zeros(2, requires_grad=True) for _ in range(2)]
    optim_module._add_combination(params[:2], [owned, transposed], g_c[:2], w_r, w_c, in_place=True)
    assert params[0].grad is owned and owned.tolist() == [7.0, 14.0]
    assert params[1].grad is transposed and transposed.tolist() == [[7.0], [14.0]]
    optim_module._add_combination(params[2:], [batched[0], expanded], g_c[2:], w_r, w_c, in_place=True)
    assert batched.tolist() == [[1.0, 2.0], [3.0, 4.0]] and expanded.tolist() == [1.0, 1.0]
    assert params[2].grad.tolist() == [7.0, 14.0] and params[3].grad.tolist() == [7.0, 12.0]
    params[0].grad = None
    again = torch.tensor([1.0, 2.0])
    optim_module._add_combination(params[:1], [again], g_c[:1], w_r, w_c, in_place=False)
    assert again.tolist() == [1.0, 2.0] and params[0].grad.tolist() == [7.0, 14.0]


@pytest.mark.parametrize("k", [1, 2])
def test_parameters_handed_one_gradient_tensor_get_their_own_step(k):
    """Autograd gives both inputs of ``a + b`` the very same gradient tensor. The combination written into it
    for one parameter must not become the other's (each parameter gets h of its own gradients, equal to the
    harmonic gradient of the concatenated gradients), and parameters only the reward reaches, handed one tensor
    between them, do not share a ``.grad`` that a second backward then adds into twice."""
    torch.manual_seed(0)
    a, b, c, d = (torch.randn(3, requires_grad=True) for _ in range(4))
    lam = torch.tensor(0.3) if k == 1 else torch.tensor([0.3, 0.2])
    weights = torch.tensor([1.0, -2.0, 0.5])

    def losses():
        s, t = a + b, c + d  # c and d: reached by the reward only
        cost = ((s * weights).sum() + (a ** 2).sum()).reshape(1)
        if k == 2:
            cost = torch.cat((cost, (b ** 3).sum().reshape(1)))
        return (s ** 2).sum() + (t ** 2).sum(), cost.reshape(()) if k == 1 else cost

    loss_r, loss_c = losses()
    g_a, g_b, g_c, g_d = torch.autograd.grad(loss_r, [a, b, c, d], retain_graph=True)
    assert g_a is g_b and g_c is g_d  # the premise: one tensor for both parameters of each sum
    g_r = torch.cat(torch.autograd.grad(loss_r, [a, b], retain_graph=True))
    rows = [torch.cat(torch.autograd.grad(loss_c.reshape(-1)[i], [a, b], retain_graph=True)) for i in range(k)]
    g_reward_only = torch.cat(torch.autograd.grad(loss_r, [c, d]))
    expected = harmonic_gradient(g_r, rows[0] if k == 1 else torch.stack(rows), lam, 0.9, adaptive=True)
    harmonic_backward(*losses(), lam, [a, b, c, d], rho0=0.9)
    torch.testing.assert_close(torch.cat([a.grad, b.grad]), expected)
    torch.testing.assert_close(torch.cat([c.grad, d.grad]), g_reward_only)
    assert c.grad is not d.grad
    harmonic_backward(*losses(), lam, [a, b, c, d], rho0=0.9)  # accumulates, as backward() does
    torch.testing.assert_close(torch.cat([a.grad, b.grad]), 2 * expected)
    torch.testing.assert_close(torch.cat([c.grad, d.grad]), 2 * g_reward_only)


def test_renamed_cost_keys_are_read_under_either_name_with_a_deprecation():
    """The unscaled cost objective was 'loss_actor_cost' / 'loss_objective_cost' before the losses' loss_* entries
    became the plain Lagrangian terms; a mapping under one name is read for the other, with a DeprecationWarning,
    and the step is the same."""
    grads = []
    for key, cost_key in (("actor_cost", "actor_cost"), ("loss_actor_cost", "actor_cost"),
                          ("actor_cost", "loss_actor_cost"), ("objective_cost", "loss_objective_cost")):
        model, x = make(3)
        opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), cost_key=cost_key)
        td = model.losses(x)
        td = td.rename_key_("loss_actor_cost", key) if key != "loss_actor_cost" else td
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            opt.backward(td)
        renamed = [w for w in caught if issubclass(w.category, DeprecationWarning)]
        assert bool(renamed) == (key != cost_key), (key, cost_key)
        grads.append([p.grad.clone() for p in model.parameters() if p.grad is not None])
    for other in grads[1:]:
        for a, b in zip(grads[0], other):
            assert torch.equal(a, b)


def test_a_harmonic_gradient_discarded_before_any_step_warns():
    """Stepping before backward (the gradient is written after the step and zeroed before the next one) moves
    nothing: the next backward warns. The right order, and accumulation over two backward calls, do not."""
    model, x = make(4)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1))
    before = [p.clone() for p in model.parameters()]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):  # the wrong order
            opt.step()
            opt.backward(model.losses(x))
            opt.zero_grad()
    assert any("discarded" in str(w.message) for w in caught)
    assert all(torch.equal(a, b) for a, b in zip(before, model.parameters()))  # indeed nothing moved
    # fused Adam moves the parameters without bumping their version counters: still seen as a step
    opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(model.parameters(), lr=0.1, fused=True))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):  # the right order, then two accumulated backward calls before one step
            opt.zero_grad()
            opt.backward(model.losses(x))
            opt.step()
        opt.zero_grad()
        opt.backward(model.losses(x))
        opt.backward(model.losses(x))
        opt.step()
    assert not [w for w in caught if "discarded" in str(w.message)]


# --- the step as a function, and the wrapper as its optimizer facade --------------------------------------
@pytest.mark.parametrize("mode", ["sequential", "batched"])
def test_harmonic_backward_is_the_wrappers_step_bit_for_bit(mode):
    """``harmonic_backward`` on the three tensors writes the .grad the wrapper writes from the loss mapping, and
    returns the same statistics; both equal the hand-made harmonic step."""
    from hcrl_torchrl.backward import ObjectiveGradients, harmonic_backward

    model, x = make(21)
    twin = copy.deepcopy(model)
    grads = expected_grads(copy.deepcopy(model), x)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), backward=mode)
    assert opt.backward(model.losses(x))
    td = twin.losses(x)
    step = harmonic_backward(td["loss_actor"], td["loss_actor_cost"], td["lagrange"], list(twin.parameters()),
                             rho0=0.9, adaptive=True, gradients=ObjectiveGradients(mode))
    assert step.written and step.stats.keys() == opt.last_stats.keys()
    for name, value in step.stats.items():
        assert torch.equal(value, opt.last_stats[name]), name
    for (name, p), q in zip(model.named_parameters(), twin.parameters()):
        assert (p.grad is None) == (q.grad is None) and (p.grad is None or torch.equal(p.grad, q.grad)), name
    for p_ref, p in zip(grads, [*model.trunk.parameters(), *model.reward_head.parameters(),
                                *model.cost_head.parameters()]):
        torch.testing.assert_close(p.grad, grads[p_ref], rtol=1e-5, atol=1e-6)
    assert model.unused.weight.grad is None


def test_harmonic_backward_policies_and_input_errors():
    """The non-finite policies are objects: skip counts and writes nothing, raise names the input; bad inputs
    are refused before any gradient is computed."""
    from hcrl_torchrl.backward import SkipNonFinite, harmonic_backward

    model, x = make(22)
    params = list(model.parameters())
    td = model.losses(x)
    skip = SkipNonFinite()
    step = harmonic_backward(td["loss_actor"] * float("nan"), td["loss_actor_cost"], 0.5, params, nonfinite=skip)
    assert not step.written and skip.skipped == 1 and all(p.grad is None for p in params)
    td = model.losses(x)
    with pytest.raises(FloatingPointError, match=r"non-finite value of the cost loss \(inf\)"):
        harmonic_backward(td["loss_actor"], td["loss_actor_cost"] * float("inf"), 0.5, params)
    td = model.losses(x)
    with pytest.raises(ValueError, match="the multiplier must be >= 0, got -0.5"):
        harmonic_backward(td["loss_actor"], td["loss_actor_cost"], -0.5, params)
    with pytest.raises(ValueError, match=r"the reward loss must be a scalar tensor, got \(16, 1\)"):
        harmonic_backward(model.reward_head(model.trunk(x)), td["loss_actor_cost"], 0.5, params)
    with pytest.raises(ValueError, match=r"rho0 must be in \[0, 1\), got 1.5"):
        harmonic_backward(td["loss_actor"], td["loss_actor_cost"], 0.5, params, rho0=1.5)
    with pytest.raises(ValueError, match="nonfinite must be one of"):
        harmonic_backward(td["loss_actor"], td["loss_actor_cost"], 0.5, params, nonfinite="ignore")
    assert all(p.grad is None for p in params)


def test_the_facade_is_the_inner_optimizer_live_after_a_load_and_for_hooks():
    """param_groups, state and defaults are read from the inner optimizer, also after the inner optimizer's own
    load_state_dict replaced its lists; a scheduler on the wrapper then schedules the inner one; step hooks
    registered on the wrapper run around the inner step; a pickled wrapper steps like the original."""
    import pickle

    model, x = make(23)
    inner = torch.optim.Adam(model.parameters(), lr=1e-2)
    opt = HarmonicGradientOptimizerWrapper(inner)
    opt.step(model.losses(x))
    saved = inner.state_dict()
    inner.load_state_dict(saved)  # builds new param_groups on the inner optimizer
    assert opt.param_groups is inner.param_groups and opt.state is inner.state and opt.defaults is inner.defaults
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=0.5)
    calls = []
    pre = opt.register_step_pre_hook(lambda o, args, kwargs: calls.append(("pre", o)))
    post = opt.register_step_post_hook(lambda o, args, kwargs: calls.append(("post", o)))
    opt.zero_grad()
    opt.step(model.losses(x))
    sched.step()
    assert inner.param_groups[0]["lr"] == pytest.approx(5e-3)
    assert calls == [("pre", inner), ("post", inner)]
    pre.remove(), post.remove()
    clone = pickle.loads(pickle.dumps((model, opt)))
    for m, o in ((model, opt), clone):
        o.zero_grad()
        o.step(m.losses(x))
    for p, q in zip(model.parameters(), clone[0].parameters()):
        assert torch.equal(p, q)


def test_keys_are_settable_after_construction_and_checked():
    """TorchRL's Trainer stepper points the wrapper at its loss's entries after building it: setting a key changes
    what the next backward reads, and a bad one (an empty list) is refused by name."""
    model, x = make(24)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), cost_key="missing")
    with pytest.raises(KeyError, match="cost loss key 'missing'"):
        opt.backward(model.losses(x))
    opt.cost_key = "loss_actor_cost"
    assert opt.backward(model.losses(x)) and opt.cost_key == "loss_actor_cost"
    with pytest.raises(ValueError, match="reward_key must be a key or a non-empty list of keys, got \\[\\]"):
        opt.reward_key = []
    assert opt.reward_key == "loss_actor"


def test_a_sparse_gradient_is_refused_naming_the_parameter_before_anything_is_written():
    """nn.Embedding(sparse=True) gives a sparse gradient, which the Gram and the combination cannot take: a
    ValueError names the parameter and its layout, and no .grad is written."""
    emb, lin = nn.Embedding(10, 3, sparse=True), nn.Linear(3, 1)
    params = list(emb.parameters()) + list(lin.parameters())
    y = lin(emb(torch.tensor([1, 2, 3]))).sum()
    with pytest.raises(ValueError, match=r"parameter 0 \(shape \(10, 3\)\) got a torch.sparse_coo"):
        harmonic_backward(y + (lin.weight ** 2).sum(), lin.weight.sum() * 2, torch.tensor(0.5), params)
    assert all(p.grad is None for p in params)
