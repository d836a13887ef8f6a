"""Playing policies against each other: the reference policies, whole episodes as one
`lax.scan`, and win / loss / draw counts with Wilson intervals."""
