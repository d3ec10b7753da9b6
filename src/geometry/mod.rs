//! Host geometry: pose encodings, cameras, unprojection, SE(3)/Sim(3) alignment.
