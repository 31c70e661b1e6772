"""The PPO minibatch update as one compiled graph: loss forward, every backward and (HLag) the harmonic solve.

:class:`CompiledPPOStep` is what :class:`~hcrl_torchrl.training.PPOAgent` runs for a minibatch update with
``agent.compile=true``. One ``torch.compile``'d function takes the minibatch and does the loss forward, the
backward of the critics and of the actor's objective and the write into ``.grad``; dynamo traces the backward
into the same compiled program (``compiled_autograd`` with ``trace_autograd_ops``), so no autograd engine runs
op by op. The grouped optimizer's fused Adam step (one kernel over every tensor already; ``torch.compile`` of
``optimizer.step`` measured no faster, bench.micro.ppo_floor) stays outside.

* **Lag** (any weighted-sum method: ``lag``, ``pid``, ``none``, ``ipo``, ``rcpo``): one backward of
  ``loss_critic + loss_critic_cost + objective``, as the eager compiled update does.
* **HLag** (one cost; ``normalize`` divides both objectives by 1 + lambda first, as the eager
  :class:`~hcrl_torchrl.constraints.HarmonicUpdate`): the critics' backward, ``g_r`` and
  ``g_c`` by two ``autograd.grad`` passes over the actor's parameters, the Gram
  (:func:`~hcrl_torchrl.harmonic.gram_sum`), the closed-form weights
  (:func:`~hcrl_torchrl.harmonic.harmonic_weights`) and ``p.grad = w_r g_r + w_c g_c``, all in the graph:
  what :func:`~hcrl_torchrl.backward.harmonic_backward` computes when every actor parameter is reached by both
  losses (the case checked at trace time). Its finiteness flag is read after the call (one read of a CPU
  scalar); a non-finite step is redone on the eager path, whose non-finite policy then raises or skips. With
  ``inactive_step="lagrangian"``, a batch whose J_c is within the limit takes the Lagrangian backward instead
  (one graph for each value of the per-batch flag).

It declines (the agent takes its eager path, the reason logged once on ``hcrl_torchrl.fastpath``) when the
actor update is another kind, K cost components of the harmonic step, a ``functional`` loss (the config's default is not), an upstream ``ClipPPOLoss.forward`` other than the pinned one,
inside :func:`~hcrl_torchrl.fastpath.declining`, or when compiling fails (the first call's exception: nothing
has stepped yet, so the eager step that follows is the step that would have run). It never raises.

With ``cudagraphs=True`` (``agent.cudagraphs=true``) the graph is compiled with ``mode="reduce-overhead"``:
on a CUDA device inductor captures it as a CUDA graph and replays it per minibatch (TorchRL's own PPO scripts'
``cudagraphs`` option, here through inductor's graph trees), with no kernel launched one by one. Each call marks
a new step (``torch.compiler.cudagraph_mark_step_begin``), and the metrics it returns are copied out of the
graph's memory, which the next replay overwrites. The one host read per update that remains is HLag's
finiteness flag. On another device there is nothing to capture: the step runs compiled without capture and says
so once on ``hcrl_torchrl.fastpath``. Whether inductor captured the graph is its own decision (it skips capture,
logging why, e.g. for a CPU tensor in the graph); :meth:`CompiledPPOStep.cudagraph_skips` reads its counter.
"""

from __future__ import annotations

import logging

import torch
from torch import Tensor

from ..backward import STAT_NAMES
from ..constraints import HarmonicUpdate, WeightedSumUpdate
from ..fastpath import FastPath, UpstreamPin, decide
from ..harmonic import gram_sum, harmonic_weights

__all__ = ["CompiledPPOStep", "METRIC_KEYS", "capture_mode"]

log = logging.getLogger("hcrl_torchrl.fastpath")

#: the loss outputs a minibatch update returns as metrics
METRIC_KEYS = ("loss_objective", "objective_cost", "loss_critic", "loss_critic_cost", "kl_approx")


def _clip_ppo_forward():
    from torchrl.objectives import ClipPPOLoss

    return [ClipPPOLoss.forward]


#: the upstream loss whose forward the compiled graph traces (tested against torchrl 0.15)
CLIP_PPO_PIN = UpstreamPin("torchrl ClipPPOLoss.forward", _clip_ppo_forward, {"fbfd8cb3775721d2"}, "torchrl 0.15")


def capture_mode(device, cudagraphs: bool) -> tuple[str | None, str]:
    """The ``torch.compile`` mode of the step, and why a requested capture is not made (empty when it is, or
    when none was asked for): ``"reduce-overhead"`` (CUDA-graph capture) for ``cudagraphs`` on a CUDA device."""
    if not cudagraphs:
        return None, ""
    device = torch.device(device)
    if device.type != "cuda":
        return None, f"agent.cudagraphs=true, but the run's device is {device} (CUDA graphs need a CUDA device)"
    return "reduce-overhead", ""


class _WatchOutsideGraphs:
    """The loss's ``_watch_parameters`` (a diagnostic, ``torch.compiler.disable``'d: a graph break at the top of
    its forward, which would put the loss's graph and the backward in two frames) as an instance attribute that
    does nothing while dynamo traces and the real thing otherwise: the compiled step calls the real one eagerly
    before each compiled call, so the diagnostic still runs once per update, and eager forwards are unchanged."""

    def __init__(self, loss) -> None:
        self.loss = loss

    def __call__(self) -> None:
        if not torch.compiler.is_compiling():
            type(self.loss)._watch_parameters(self.loss)


class _Declined(Exception):
    """Raised while tracing when the graph cannot be the eager step's (caught: the eager path runs)."""


class CompiledPPOStep:
    """The compiled minibatch update of ``agent`` (a :class:`~hcrl_torchrl.training.PPOAgent`), or a declined one.

    ``step(minibatch)`` zeroes the gradients and runs forward and backward (no optimizer step); it returns the
    update's metrics, or None when the eager path must run instead (declined now or before; the gradients are
    then zeroed again, the parameters untouched).
    """

    def __init__(self, agent, *, cudagraphs: bool = False) -> None:
        self.agent = agent
        self.decision: FastPath = decide("ppo.compiled_step", self._check)
        self.mode, why = capture_mode(getattr(agent, "device", torch.device("cpu")), cudagraphs)
        if why:
            log.warning("PPO minibatch step not captured as a CUDA graph (it runs compiled without): %s", why)
        self._logged = False
        self._fn = None
        self.calls = 0  # compiled updates that ran
        self.params = [p for group in agent.optimizer.param_groups for p in group["params"] if p.requires_grad]
        self.compile_failed = False  # declined because compiling raised: the agent's eager path is fully eager
        # a declined harmonic step runs eager, not the forward-only compiled loss: its two gradient passes through
        # a forward-only compiled graph each run that graph's whole backward, slower than eager (6.6 against
        # 4.6 ms per minibatch at the paper's networks: `git show 2e07284:bench/results/ppo_floor.json`,
        # hlag_compiled_fwd)
        self._harmonic = isinstance(agent.actor_update, HarmonicUpdate)
        if not self.decision:
            self._decline(self.decision.reason)
        elif hasattr(type(agent.loss), "_watch_parameters"):
            agent.loss.__dict__["_watch_parameters"] = _WatchOutsideGraphs(agent.loss)

    @property
    def active(self) -> bool:
        return bool(self.decision)

    @property
    def declines_to_eager(self) -> bool:
        """What runs the updates this step does not (all of them once it has declined, a non-finite harmonic step's
        redo): the fully eager update (True: a harmonic step, or compiling failed) or the forward-only compiled
        loss (False)."""
        return self._harmonic or self.compile_failed

    # --- the decision --------------------------------------------------------------------------------
    def _check(self) -> str | None:
        agent, loss = self.agent, self.agent.loss
        if not hasattr(torch, "compile") or not hasattr(torch._dynamo.config, "compiled_autograd"):
            return "this torch has no torch.compile with compiled autograd"
        if not hasattr(torch._dynamo.config, "trace_autograd_ops"):
            return "this torch's dynamo cannot trace autograd ops (torch._dynamo.config.trace_autograd_ops)"
        if getattr(loss, "functional", True):  # the config's default (agent.functional=false) is what is tested
            return "the loss is functional (agent.functional=true: parameters as TensorDictParams, not traced here)"
        if getattr(loss, "num_costs", 1) != 1 and isinstance(agent.actor_update, HarmonicUpdate):
            return f"{loss.num_costs} cost components (the compiled harmonic step takes one)"
        update = agent.actor_update
        if not isinstance(update, (HarmonicUpdate, WeightedSumUpdate)):
            return f"the actor update is a {type(update).__name__} (compiled: weighted sums and the harmonic step)"
        params = [p for group in agent.optimizer.param_groups for p in group["params"]]
        if any(p.dtype != torch.float32 for p in params):
            return "parameters other than float32"
        return CLIP_PPO_PIN.mismatch()

    def _decline(self, reason: str) -> None:
        self.decision = FastPath("ppo.compiled_step", False, reason)
        if not self._logged:
            self._logged = True
            log.warning("PPO compiled minibatch step declined, %s runs: %s",
                        "the eager step" if self.declines_to_eager else "the forward-only compiled loss", reason)

    # --- the graph -----------------------------------------------------------------------------------
    def _body(self):
        # the backward's inputs are named: dynamo's backward() finds leaves by itself only among the tensors it saw
        # as inputs, and a module reached through a closure is not among them (its backward would do nothing)
        agent, loss = self.agent, self.agent.loss
        update = agent.actor_update
        if isinstance(update, WeightedSumUpdate):
            objective, params = update.objective, self.params

            def body(minibatch):
                out = loss(minibatch)
                (out["loss_critic"] + out["loss_critic_cost"] + objective(out)).backward(inputs=params)
                return {k: out[k].detach() for k in METRIC_KEYS}, None

            return body
        wrapper = update.wrapper
        keys, rho0, adaptive = wrapper.keys, wrapper.rho0, wrapper.adaptive_rho
        actor_params = [p for group in wrapper.param_groups for p in group["params"] if p.requires_grad]
        ids = {id(p) for p in actor_params}
        critic_params = [p for p in self.params if id(p) not in ids]
        params = self.params

        def body(minibatch):
            out = loss(minibatch)
            reward = keys.reward if isinstance(keys.reward, list) else [keys.reward]
            loss_r = sum(out[k] for k in reward).reshape(())
            loss_c = out[keys.cost].reshape(())
            lam = out[keys.multiplier].detach().reshape(())
            if update.inactive_step == "lagrangian" and not update.constraint_active:
                # (a Python flag set once per batch: dynamo guards on it, one graph for each value)
                objective = update.inactive_objective(loss_r, loss_c, lam)
                (out["loss_critic"] + out["loss_critic_cost"] + objective).backward(inputs=params)
                return {**{k: out[k].detach() for k in METRIC_KEYS},
                        "harmonic/inactive": torch.ones((), device=lam.device)}, None
            (out["loss_critic"] + out["loss_critic_cost"]).backward(inputs=critic_params, retain_graph=True)
            scale = update.normalizer(lam)  # OmniSafe's normalised objectives: h / (1 + lambda)
            if scale is not None:
                loss_r, loss_c = loss_r / scale, loss_c / scale
            grads_r = torch.autograd.grad(loss_r, actor_params, retain_graph=True, allow_unused=True)
            grads_c = torch.autograd.grad(loss_c, actor_params, allow_unused=True)
            if any(g is None for g in (*grads_r, *grads_c)):
                raise _Declined("an actor parameter is not reached by both objectives")
            solved = harmonic_weights(gram_sum(grads_r, grads_c), lam, rho0, adaptive=adaptive)
            w_r, w_c = solved.w_r.to(grads_r[0].dtype), solved.w_c.to(grads_r[0].dtype)
            for p, g_r, g_c in zip(actor_params, grads_r, grads_c):
                p.grad = w_r * g_r + w_c * g_c
            stats = {f"harmonic/{name}": getattr(solved, name).detach() for name in STAT_NAMES if name != "finite"}
            if update.inactive_step == "lagrangian":
                stats["harmonic/inactive"] = torch.zeros((), device=lam.device)
            return {**{k: out[k].detach() for k in METRIC_KEYS}, **stats}, solved.finite

        return body

    def _compile(self, body):
        """``torch.compile`` of the step's body (static shapes: one graph per minibatch size, the last minibatch
        of an epoch may be shorter; ``mode="reduce-overhead"`` when captured); compiling happens at the first
        call, whose exception declines."""
        return torch.compile(body, dynamic=False, mode=self.mode)

    @staticmethod
    def cudagraph_skips() -> int:
        """How many graphs inductor declined to capture as CUDA graphs in this process (its counter; each skip
        is logged by inductor with its reason): 0 after a captured run."""
        from torch._dynamo.utils import counters

        return int(counters["inductor"]["cudagraph_skips"])

    def _context(self):
        from .agents import _no_donated_buffers

        config = torch._dynamo.config.patch(compiled_autograd=True, trace_autograd_ops=True)
        return config, _no_donated_buffers()

    def step(self, minibatch) -> dict[str, Tensor] | None:
        if not self.decision:
            return None
        optimizer = self.agent.optimizer
        optimizer.zero_grad(set_to_none=True)
        config, buffers = self._context()
        try:
            if self._fn is None:
                self._fn = self._compile(self._body())
            watch = getattr(type(self.agent.loss), "_watch_parameters", None)
            if watch is not None:
                watch(self.agent.loss)  # (skipped inside the graph: see _WatchOutsideGraphs)
            with config, buffers:
                if self.mode is not None:
                    torch.compiler.cudagraph_mark_step_begin()
                metrics, finite = self._fn(minibatch)
                if self.mode is not None:  # the graph's outputs live in memory the next replay overwrites
                    metrics = {k: v.clone() for k, v in metrics.items()}
                    finite = None if finite is None else finite.clone()
        except Exception as err:  # noqa: BLE001 - any failure to compile or run means "the eager step"
            # (nothing has stepped: the optimizer steps after this call, so the eager step is the same update)
            text = str(err).splitlines()[0] if str(err) else ""
            self.compile_failed = not isinstance(err, _Declined)
            self._decline(f"{'declined while tracing' if isinstance(err, _Declined) else 'compiling the step failed'} "
                          f"({type(err).__name__}: {text})")
            optimizer.zero_grad(set_to_none=True)
            return None
        if finite is not None and not bool(finite):  # the eager path's non-finite policy decides
            optimizer.zero_grad(set_to_none=True)
            return None
        if any(p.grad is None for p in self.params):  # a backward that reached nothing: never step on that
            self._decline("the compiled backward left a parameter without a gradient")
            optimizer.zero_grad(set_to_none=True)
            return None
        self.calls += 1
        wrapper = getattr(self.agent.actor_update, "wrapper", None)
        if wrapper is not None and finite is not None:  # what the wrapper's own backward leaves for its readers
            wrapper.last_stats = {**{k.split("/", 1)[1]: v for k, v in metrics.items()
                                     if k.startswith("harmonic/") and k != "harmonic/inactive"}, "finite": finite}
        return metrics
