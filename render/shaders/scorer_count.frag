#version 450
// Projection scorer, coverage pass: runs once per covered pixel centre of layer gl_Layer
// (= hypothesis x view) and sets the pixel's bit in `visited`, so a pixel is counted once however
// many triangles cover it (no depth test). The counts are formed from the bits by scorer_reduce.comp.
layout(binding = 0, r32ui) uniform coherent uimage2DArray visited;  // (ceil(W / 32), H, layers)

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    imageAtomicOr(visited, ivec3(p.x >> 5, p.y, gl_Layer), 1u << uint(p.x & 31));
}
