# G-HGG: HGG with a graph distance built once from the obstacles' positions at reset, assumed static (docs/design.md, "Methods")
name: ghgg
hgg: true
distance: graph
