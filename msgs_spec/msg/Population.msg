# The genomes of one generation, in evaluation order (fish k in the batch = genomes[k]).
uint32 generation
Genome[] genomes
