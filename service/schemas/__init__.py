"""The contract's JSON documents as pydantic v2 models, one module per resource.

They own the shapes and the types at the HTTP edge (finite, bounded numbers; sized vectors and
matrices; URL-safe ids; bounded strings); the domain parsers (`Assembly.from_dict`, `parse_poses`,
`parse_config`, `Localizer.check`) are then fed the validated data and keep the semantic checks.
Request models forbid unknown fields (a typo is an error, not silently dropped); response models
allow them, so that an extension of a domain document is served, and `tests/service/test_schemas.py`
holds the two to the same fields.
"""
