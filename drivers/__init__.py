"""Everything CAN: buses from config, DBC codecs, endpoints on both sides, bus load."""
