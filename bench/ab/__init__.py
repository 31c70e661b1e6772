"""A/B benches: the working tree against git revisions of one module, loaded beside it, interleaved in one
process (bench.common.revision.module_of)."""
