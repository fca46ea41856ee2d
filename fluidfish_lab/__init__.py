"""The Fluid Fish lab: the `fluidfish` command and what it runs over the three nodes: the
paper's experiment grid (`grid`), experiments and their trials (`experiment`), the bags read,
replayed and re-simulated (`bags`), the analysis and REPLICATION.md (`analysis`), the
inspection verbs (`probe`) and `make bench` (`bench`). It imports the node packages; none of
them imports it."""
