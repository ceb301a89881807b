#version 330
// Writes one float per pixel: the camera z (mm) of the surface with its 5 lowest mantissa bits
// replaced by the body-part label (1..31). Positive floats order like their bit patterns, so MIN
// blending keeps the nearest surface together with its label, independent of drawing order
// (no depth buffer needed). Relative depth precision 2^-19 (0.01 mm at 5 m).

uniform usampler2D face_part;  // R8UI, label of triangle t at texel (t % 4096, t / 4096)

in float v_zcam;
out float out_key;

void main() {
    uint label = texelFetch(face_part, ivec2(gl_PrimitiveID % 4096, gl_PrimitiveID / 4096), 0).r;
    out_key = uintBitsToFloat((floatBitsToUint(max(v_zcam, 1e-3)) & ~31u) | label);
}
