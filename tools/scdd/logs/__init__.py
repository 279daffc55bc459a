"""Reading what the loop records: the LCM messages' layout (decoded without lcm-gen's code), the
LCM log reader, and a log's columns (measured data, `scdd log2csv`)."""
