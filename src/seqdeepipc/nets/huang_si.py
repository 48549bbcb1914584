"""Huang et al. reading Seq-DeepIPC's inputs (the paper's "variants of theirs that consume the same inputs").

Huang et al. already read RGB-D and the command; the smallest change that adds the GNSS inputs is to
concatenate the two route points and the speed to the 2048-d pooled latent, so every command head
starts with Linear(2048 + 5 -> 256). Encoder, seg U-Net, heads and de-normalisation are otherwise
Huang et al.'s.
"""

from __future__ import annotations

from seqdeepipc.nets import huang  # noqa: F401  (registers the base model)
from seqdeepipc.nets.registry import register_variant

register_variant(
    "huang_si", base="huang", fixed={"gnss_input": True}, display="Huang et al. (same inputs)", row=11
)
