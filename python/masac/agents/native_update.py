"""The (MA)SAC update of the fused precisions in one native call: ``masac._native.SacUpdate``
(the crate ``ensemble_mlp``) runs Eqs. 4-11, the temperatures and the target critics' Polyak
averaging of :mod:`masac.agents.losses` on the arrays of the learner's own tensors. The
networks' hidden-layer products take bfloat16 operands with ``precision="bf16-fused"`` and
float32 ones with ``"fp32-fused"`` (:data:`masac.agents.native_mlp.FUSED_OPERANDS`); both sum
in float32, and everything else is float32 either way.

The native update reads and writes the tensors' memory in place (the networks, the target
critics, the temperatures and the three Adams' states), so the learner's tensors are always its
state: ``save``, ``predict`` and the autograd update see what the native one wrote, and a
checkpoint has the same keys whichever update trained it.
"""

from __future__ import annotations

import torch


class NativeUpdate:
    """The native update of :class:`masac.agents.MASAC` (a part of that class: the attributes
    it reads are set by ``MASAC.__init__``)."""

    def _native(self):
        """The native update of a fused precision: ``masac._native.SacUpdate`` on the
        arrays of this learner's tensors, built once (Adam's states created as torch creates
        them, so that a checkpoint holds them either way)."""
        if self._native_update is None:
            from masac import _native

            c = self.config

            def arrays(tensors):
                return [t.detach().numpy() for t in tensors]

            def adam_states(opt):
                params = opt.param_groups[0]["params"]
                for p in params:
                    if not opt.state.get(p):
                        opt.state[p] = {
                            "step": torch.zeros((), dtype=torch.float32),
                            "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                            "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
                        }
                st = [opt.state[p] for p in params]
                return (
                    arrays(s["exp_avg"] for s in st),
                    arrays(s["exp_avg_sq"] for s in st),
                    arrays(s["step"].view(1) for s in st),
                )

            group = self.critic_opt.param_groups[0]
            prior = self.actor.prior
            self._native_update = _native.SacUpdate(
                self.n,
                self.obs_dim,
                self.act_dim,
                c.batch_size,
                list(c.hidden),
                list(self._critic_hidden),
                None if prior is None else prior.contiguous().numpy(),
                arrays(self.actor.parameters()),
                arrays(self._critic_params),
                arrays(self._target_params),
                self.log_alpha.detach().numpy(),
                adam_states(self.actor_opt),
                adam_states(self.critic_opt),
                adam_states(self.alpha_opt),
                group["lr"],
                group["betas"],
                group["eps"],
                c.tau,
                self.target_entropy,
                c.autotune_alpha,
                c.critic_layer_norm,
                kernel=self.kernel,
                operands=self._operands,
                threads=c.torch_threads or torch.get_num_threads(),
            )
        return self._native_update

    def _train_step_native(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The update on batch ``b`` in one native call; its statistics as tensors."""
        keys = ("inputs", "action", "reward", "discount", "noise")
        stats = self._native().step(*(b[k].numpy() for k in keys))
        self.num_updates += 1
        return dict(zip(("critic_loss", "actor_loss", "q", "alpha"), map(torch.tensor, stats), strict=True))
