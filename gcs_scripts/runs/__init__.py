"""Run directories: their format (one reader, one writer, one schema check), the capture of a
live vehicle into one, and the accounting of its streams' sequence numbers."""
