"""nutmon.schemas: the message contract and what both sides of the bus share.

The contract's structs (`types`, `documents`, `messages`), their generated JSON Schemas beside them,
the codec, the project's errors, and `bus/` (the Zenoh plumbing every node uses). It imports nothing
else of nutmon; everything else may import it.
"""

__all__ = []
