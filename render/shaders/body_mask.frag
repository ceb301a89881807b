#version 330
// Silhouette only: the cleared 1.0 (background) becomes 0.0 wherever the body covers a pixel
// centre (MIN blending into a one-byte normalised target).

out float out_mask;

void main() {
    out_mask = 0.0;
}
