"""tandem's common library: keys, codec, bus, runtime, config, geometry, models."""
