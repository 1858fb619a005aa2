# A small warehouse: a hub of degree 5, two loops (north-east and south-west),
# three dead-end spurs (docks and a charger). Lengths in metres; omitted lengths
# are the planar lengths of the drawn polylines.
name: demo
vertices:
  hub: [0.0, 0.0]
  north: [0.0, 3.0]
  east: [3.0, 0.0]
  south: [0.0, -3.0]
  west: [-3.0, 0.0]
  corner_ne: [3.0, 3.0]
  corner_sw: [-3.0, -3.0]
  dock_n: [0.0, 5.0]
  dock_e: [5.5, 0.0]
  charger: [-5.0, 0.0]
edges:
  a: [hub, north]
  b: [hub, east]
  c: [hub, south]
  d: [hub, west]
  diag: [hub, corner_ne]
  top: [north, corner_ne]
  right: [corner_ne, east]
  bottom: {tail: south, head: corner_sw, points: [[-1.8, -3.6]]}
  left: [corner_sw, west]
  spur_n: [north, dock_n]
  spur_e: [east, dock_e]
  spur_w: [west, charger, 2.0]
