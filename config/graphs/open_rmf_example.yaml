# An Open-RMF navigation graph (the format fleet adapters read), written for this project:
# one level, a corridor with a side loop and a charger. Lanes are directed; each pair below is
# bidirectional and becomes one guide-path edge. Vertex 2 has no name (imported as L1_v2).
building_name: small_office
levels:
  L1:
    vertices:
      - [0.0, 0.0, {name: lobby}]
      - [4.0, 0.0, {name: junction}]
      - [8.0, 0.0, {name: ''}]
      - [4.0, 3.0, {name: pantry, is_holding_point: true}]
      - [8.0, 3.0, {name: office}]
      - [4.0, -2.5, {name: charger, is_charger: true, is_parking_spot: true}]
    lanes:
      - [0, 1, {speed_limit: 0.0}]
      - [1, 0, {speed_limit: 0.0}]
      - [1, 2, {speed_limit: 0.0}]
      - [2, 1, {speed_limit: 0.0}]
      - [1, 3, {speed_limit: 0.0}]
      - [3, 1, {speed_limit: 0.0}]
      - [3, 4, {speed_limit: 0.0}]
      - [4, 3, {speed_limit: 0.0}]
      - [4, 2, {speed_limit: 0.0}]
      - [2, 4, {speed_limit: 0.0}]
      - [1, 5, {speed_limit: 0.5}]
      - [5, 1, {speed_limit: 0.5}]
