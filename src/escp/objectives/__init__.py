"""Encoder objectives, one file each; `OBJECTIVES` maps a registry name to its loss."""

from escp.objectives.escp import EncoderStats, escp_authors_loss, escp_paper_loss

OBJECTIVES = {"paper": escp_paper_loss, "authors": escp_authors_loss}

__all__ = ["OBJECTIVES", "EncoderStats", "escp_authors_loss", "escp_paper_loss"]
