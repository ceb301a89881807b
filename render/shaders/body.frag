#version 330
// Writes the body-part label (1..n, 0 = background) and the camera z (mm) of the nearest surface.

uniform usampler2D face_part;  // R8UI, label of triangle t at texel (t % 4096, t / 4096)
uniform ivec2 tile_size;
uniform int atlas_cols;

in float v_zcam;
flat in int v_cell;

layout(location = 0) out uint out_label;
layout(location = 1) out float out_z;

void main() {
    ivec2 cell = ivec2(gl_FragCoord.xy) / tile_size;
    if (cell.x + cell.y * atlas_cols != v_cell) discard;  // a triangle reaching past its camera's image
    out_label = texelFetch(face_part, ivec2(gl_PrimitiveID % 4096, gl_PrimitiveID / 4096), 0).r;
    out_z = v_zcam;
}
