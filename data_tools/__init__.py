"""velnet's data tools: the motion-blur renderer, PSFs, poses, metrics and dataset importers."""
