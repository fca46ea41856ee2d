"""Fluid Fish controller core: the genome layout and the batched ANN (no ROS here)."""
from .gait import Gait, GaitError, parse_gait
from .genome import GenomeError, GenomeLayout, load_genome_file, save_genome_file
from .network import Network, transfer

__all__ = ["Gait", "GaitError", "parse_gait", "GenomeLayout", "GenomeError", "Network", "transfer", "load_genome_file", "save_genome_file"]
