"""What is measured with a structure: signed distances, winding numbers, Hausdorff
distances, alignment (ICP), statistics and tables of distances."""
