"""cil_torchrl: causal imitation learning under unobserved confounding, TorchRL-native.

Layers, in the one direction data flows:

* :mod:`cil_torchrl.identify` — causal diagrams and (sequential) π-backdoor criteria (no torch);
* :mod:`cil_torchrl.envs` — confounded SCM environments as TorchRL ``EnvBase``\\ s;
* :mod:`cil_torchrl.transforms` — the :class:`AdjustmentSetTransform` that masks a learner's view;
* :mod:`cil_torchrl.policies` — imitators (BC, conditional GAN) and their losses;
* :mod:`cil_torchrl.pipeline` — collection, training, interventional evaluation, reports;
* :mod:`cil_torchrl.interop` — gymnasium views, CausalGym's PCH interface, Minari datasets.

Importing the package registers the gymnasium ids ``cil_torchrl/<Name>-v0`` (cheaply: no torch).

The docstrings' "the paper" (its sections and figures) is the first reference below; the
identification follows the other two.

References:
    * "Gymnasium for Causal Imitation Learning": the CausalGym causal-imitation paper whose
      experiments this package reproduces ("the paper"; code on the ``eylam-imitation`` branch of
      CausalAILab's Causal-Gymnasium and Causal-RL). The text the project works from names no
      authors, venue or year.
    * J. Zhang, D. Kumor and E. Bareinboim. "Causal Imitation Learning with Unobserved Confounders".
      Advances in Neural Information Processing Systems 33 (NeurIPS), 2020.
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
"""

from cil_torchrl.interop.registration import register_gym_envs as _register_gym_envs

__version__ = "0.1.0"

__all__ = ["__version__"]

_register_gym_envs()
