"""Quantized and binary variants of the event model: quantizers, layers, cost, int8."""
