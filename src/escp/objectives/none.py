"""No encoder loss: the encoder learns from whatever RL loss reaches z (ESCP w/o CE, SAC-RNN)."""

from __future__ import annotations

from escp.objectives.base import EncoderObjective, ObjectiveOutput, tracked_task_latents


class NoObjective(EncoderObjective):
    """A zero loss; z_bar is still tracked for a critic that reads it."""

    def __init__(self, ema: float):
        super().__init__()
        self.ema = ema

    def forward(self, z_BZ, batch, zbar_MZ, seen_M, replay_size):
        zbar, seen = tracked_task_latents(z_BZ, batch.task_id, zbar_MZ, seen_M, self.ema)
        return ObjectiveOutput(z_BZ.new_zeros(z_BZ.shape[:-2]), {}, zbar, seen)
