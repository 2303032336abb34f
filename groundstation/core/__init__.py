"""The pure core: numpy in, numpy out, time and dt passed in, vectorised over drones, no I/O."""
