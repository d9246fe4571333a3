"""The (MA)SAC losses and the update step with torch's autograd (Algorithm 1, lines 27-33).

For every agent ``i`` and a batch of ``B`` transitions:

- the critics' soft Bellman residual (Eqs. 4-8): ``y = r_i + discount * (min_k Qbar_i^k(x', a')
  - alpha_i log pi_i(a'_i | s'_i))`` with the next actions ``a'`` of every agent's current
  policy, and ``sum_k mean_B 0.5 (Q_i^k(x, a) - y)^2``;
- the actor's loss (Eq. 11): ``mean_B alpha_i log pi_i(a~_i | s_i) - min_k Q_i^k(x, a~)``, where
  ``a~`` holds agent ``i``'s fresh action and the other agents' fresh actions held fixed;
- the temperature's: ``-log alpha_i (log pi_i + target_entropy)``, its gradient written down;
- Polyak averaging of the target critics with ``tau`` (not with ``crossq``, which has none).

:class:`TorchUpdate` holds them as methods of the learner (:class:`masac.agents.MASAC`). With
``precision="bf16-fused"`` or ``"fp32-fused"`` the learner runs the same update natively instead
(:mod:`masac.agents.native_update`); this one, with the networks' fused passes, is what that
native update is tested against.
"""

from __future__ import annotations

import warnings

import torch
from torch.nn import functional as nn_functional
from torch.optim.adam import adam as functional_adam


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with its fused kernel (one call updates every tensor), else the multi-tensor one."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, ValueError):  # pragma: no cover - builds without the fused kernel
        return torch.optim.Adam(params, lr=lr, foreach=True)


def adam_step(opt: torch.optim.Adam) -> None:
    """``opt.step()`` for an Adam of one parameter group whose state exists, through torch's
    functional Adam: the same kernel and arithmetic (bit-identical results) without the ~0.1 ms
    of bookkeeping per call that ``Optimizer.step`` spends on these few tensors."""
    (group,) = opt.param_groups
    params = group["params"]
    states = [opt.state.get(p) for p in params]
    plain = group["fused"] and not any(
        group[k] for k in ("amsgrad", "weight_decay", "maximize", "capturable", "differentiable")
    )
    if not plain or not all(states) or any(p.grad is None for p in params):
        opt.step()  # the first step creates the state
        return
    beta1, beta2 = group["betas"]
    functional_adam(
        params,
        [p.grad for p in params],
        [st["exp_avg"] for st in states],
        [st["exp_avg_sq"] for st in states],
        [],
        [st["step"] for st in states],
        fused=True,
        amsgrad=False,
        beta1=beta1,
        beta2=beta2,
        lr=group["lr"],
        weight_decay=0.0,
        eps=group["eps"],
        maximize=False,
    )


class TorchUpdate:
    """The losses and the autograd update step of :class:`masac.agents.MASAC` (a part of that
    class: the attributes it reads are set by ``MASAC.__init__``)."""

    def _critic_loss(self, inputs, action, reward, discount, noise, alpha):
        """The soft Bellman residual of both critics of every agent (Eqs. 4-8), and the
        critics' values."""
        dt = self._compute_dtype
        B = action.shape[0]
        s2 = inputs[1].transpose(0, 1)  # (N, B, obs): each agent's input at the next state
        x, x2 = inputs[0].reshape(B, -1), inputs[1].reshape(B, -1)  # the centralised inputs
        # Eq. 8: soft target with the target critics and the next actions of every agent.
        with torch.no_grad():
            a2, logp2 = self.actor(s2, noise=noise[0], compute_dtype=dt)  # (N, B, act), (N, B)
            a2 = a2.transpose(0, 1).reshape(B, -1)
        if self.config.crossq:
            # CrossQ: the critics themselves on (s, a) and (s', a') as one batch, whose
            # statistics normalise both halves; the next values are held fixed
            self.critic.train()
            q_both = self.critic(torch.cat([x, x2]), torch.cat([action, a2]), dt)  # (2, N, 2B)
            q, q2 = q_both[..., :B], q_both[..., B:].detach()
        else:
            with torch.no_grad():
                q2 = self.critic_target(x2, a2, dt)
        with torch.no_grad():
            soft_q2 = torch.minimum(q2[0], q2[1]) - alpha[:, None] * logp2  # (N, B)
            y = torch.addcmul(reward.T, discount, soft_q2)
        if not self.config.crossq:
            # Eqs. 4-6: both critics of every agent on the stored actions
            q = self.critic(x, action, dt)  # (2, N, B)
        # the loss sums over agents and critics the mean over the batch of 0.5 (Q - y)^2
        critic_loss = nn_functional.mse_loss(q, y.expand_as(q), reduction="sum") * (0.5 / B)
        return critic_loss, q.detach()

    def _actor_loss(self, inputs, noise, alpha):
        """Eq. 11 for every agent, and the log-probabilities of the fresh actions."""
        dt = self._compute_dtype
        B = inputs.shape[1]
        s, x = inputs[0].transpose(0, 1), inputs[0].reshape(B, -1)
        a_new, logp = self.actor(s, noise=noise[1], compute_dtype=dt)  # (N, B, act), (N, B)
        joint = a_new.transpose(0, 1).reshape(B, -1)  # (B, N * act)
        if self.n > 1:
            # agent i's joint action: its own fresh action, the other agents' fresh from their
            # current policies but held fixed
            joint = torch.where(self._own_action, joint, joint.detach())  # (N, B, N * act)
        # the critics only pass gradients through to the actions here (detach=True: their
        # weights' gradients would be discarded, so autograd skips them); CrossQ's critics
        # normalise with their running statistics here
        if self.config.crossq:
            self.critic.eval()
        q = self.critic(x, joint, dt, detach=True)
        q_pi = torch.minimum(q[0], q[1])  # (N, B)
        actor_loss = (alpha[:, None] * logp - q_pi).sum() / B
        return actor_loss, logp.detach()

    def _loss(self, name: str, *args):
        """Runs one of the losses (``critic``, ``actor``), compiled with ``torch.compile`` when
        ``compile=True``. Where its first compiled call fails, training warns and goes on with
        the uncompiled losses."""
        fn = self._losses[name]
        if not self.config.compile or self._compile_failed:
            return fn(*args)
        compiled = self._compiled.get(name)
        if compiled is not None:
            return compiled(*args)
        compiled = torch.compile(fn)
        try:
            out = compiled(*args)
        except Exception as exc:  # noqa: BLE001 - whatever stops the compiler, fall back
            self._compile_failed = True
            warnings.warn(
                f"compile: torch.compile failed ({type(exc).__name__}: "
                f"{(str(exc).strip().splitlines() or [''])[0]}); training goes on uncompiled",
                stacklevel=4,
            )
            return fn(*args)
        self._compiled[name] = compiled
        return out

    def _train_step_torch(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The update on batch ``b`` with torch's autograd (every precision; with
        a fused precision the networks' passes are the native ones, the rest torch's: the
        reference the native update is tested against)."""
        c = self.config
        alpha = self.log_alpha.exp().detach()  # (N,)

        # Eqs. 4-8: the critics on the soft Bellman residual.
        critic_loss, q = self._loss(
            "critic", b["inputs"], b["action"], b["reward"], b["discount"], b["noise"], alpha
        )
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        adam_step(self.critic_opt)

        # Eq. 11: each actor against its own centralised critic (just updated).
        actor_loss, logp = self._loss("actor", b["inputs"], b["noise"], alpha)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        adam_step(self.actor_opt)

        # Temperature of every agent towards the target entropy -|A_i|: the gradient of
        # -(log_alpha_i * (log pi_i + target)).mean() is written down directly.
        if c.autotune_alpha:
            self.log_alpha.grad = -(logp + self.target_entropy).mean(-1)
            adam_step(self.alpha_opt)

        # Line 32: Polyak averaging of the target critics.
        if not c.crossq:
            with torch.no_grad():
                torch._foreach_lerp_(self._target_params, self._critic_params, c.tau)
        self.num_updates += 1
        # the statistics (the means of alpha and q are taken when they are read)
        return {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "alpha": alpha,
            "q": q,
        }
