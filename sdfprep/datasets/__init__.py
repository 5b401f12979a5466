"""Dataset readers: the real on-disk layouts of ObMan and DexYCB -> HandObjectSample records."""

from .base import HandObjectSample, SampleReader

__all__ = ["HandObjectSample", "SampleReader"]
