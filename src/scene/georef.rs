//! The georeference of a frame's grids: world coordinates to input- and output-grid cells and
//! back, and the predictions at world points.
