"""ICARL: self-organizing partitions and cooperative response learning for
backing a truck and trailer (Hougen, Gini & Slagle, ICML 2000)."""

__version__ = "0.1.0"
