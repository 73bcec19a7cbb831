"""The synthetic egocentric interaction dataset: scene layouts, procedural human motions, instructions."""
