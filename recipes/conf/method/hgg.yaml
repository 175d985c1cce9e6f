# HGG: exploration goals from the matching of eq. 3-4 with Euclidean distances (paper Sec. III-C)
name: hgg
hgg: true
