"""Training: the network's training loop (``sc-ros train``) and the refiner's (``sc-ros train-refiner``)."""
