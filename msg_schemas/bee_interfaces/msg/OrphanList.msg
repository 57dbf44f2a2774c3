# The shared orphan list (the only thing the bees share), kept by the retask node.
uint32 step
Flower[] orphans      # owner is the failed bee the flower came from
