"""Optical encoder model: sampling, timing jitter and quantization."""
from shear_cell.encoder.model import EncoderModel, EncoderSamples, quantize

__all__ = ["EncoderModel", "EncoderSamples", "quantize"]
