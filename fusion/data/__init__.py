"""Reading the nuScenes-format store into :class:`fusion.batch.Sample` frames."""
