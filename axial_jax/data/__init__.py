"""What flows between the rig, the engines and the studies: signals, recordings and their file formats."""
