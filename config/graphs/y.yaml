# The Y-graph of the paper: centre v0, leaves v1, v2, v3, edges e_i from v0 to v_i of length 1.
# Same as the built-in `load_graph("Y")`.
name: Y
vertices:
  v0: [0.0, 0.0]
  v1: [0.0, 1.0]
  v2: [-0.866025403784439, -0.5]
  v3: [0.866025403784438, -0.5]
edges:
  e1: [v0, v1, 1.0]
  e2: [v0, v2, 1.0]
  e3: [v0, v3, 1.0]
