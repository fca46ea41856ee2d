"""Fluid Fish controller core: the genome layout and the batched ANN (no ROS here); names are
imported on first use."""

from fluidfish.lazy import lazy_exports

_WHERE = {
    **dict.fromkeys(("Gait", "GaitError", "parse_gait"), ".gait"),
    **dict.fromkeys(
        ("GenomeError", "GenomeLayout", "load_genome_file", "save_genome_file"), ".genome"
    ),
    "Network": ".network",
    "transfer": ".network",
}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
