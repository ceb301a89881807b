#version 450
// Projection scorer, counting pass: runs once per covered pixel centre of layer gl_Layer
// (= hypothesis x view). A bit per pixel in `visited` makes each pixel count once however many
// triangles cover it (no depth test); the first visit adds 1 to B (model only) or H (both),
// depending on the observed mask of the layer's view. R = |observed| - H is formed on the host.
layout(binding = 0, r32ui) uniform coherent uimage2DArray visited;  // (ceil(W / 32), H, layers)
layout(binding = 1) uniform sampler2DArray observed;                // (W, H, n_views), R8
layout(std430, binding = 1) buffer Counts { uint counts[]; };       // (layers, 2): B, H

uniform int n_views;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    int layer = gl_Layer;
    uint bit = 1u << uint(p.x & 31);
    uint old = imageAtomicOr(visited, ivec3(p.x >> 5, p.y, layer), bit);
    if ((old & bit) == 0u) {
        bool f = texelFetch(observed, ivec3(p, layer % n_views), 0).r > 0.5;
        atomicAdd(counts[2 * layer + (f ? 1 : 0)], 1u);
    }
}
