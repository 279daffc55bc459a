"""The generator: the parameter schema, the C code generation (one context, Jinja2 templates in
templates/), the fixed-size linear algebra it emits, the batch blocks, and operation counts."""
