#version 450
// Projection scorer, reduction pass: one invocation per (layer, image row) of the coverage bitmask
// (layer = hypothesis x view). B (model only) and H (both) of the row are the popcounts of
// visited & ~observed and visited & observed; rows with any pixel add them to counts[layer] (cleared
// by the host). Every word read is set back to 0, so the bitmask is clear for the next chunk without
// a separate pass. Many short invocations suit a GPU; on llvmpipe this costs ~2 % of the draw.
// Hypothesis i of the chunk is counted against observation set which[i] (layers which[i] * n_views +
// view of `observed`): the hypotheses of several frames or trackers share one draw.
layout(local_size_x = 64) in;
layout(binding = 0, r32ui) uniform coherent uimage2DArray visited;   // (words, H, layers)
layout(binding = 1, r32ui) uniform readonly uimage2DArray observed;  // (words, H, sets * n_views) bits
layout(std430, binding = 1) buffer Counts { uint counts[]; };        // (layers, 2): B, H
layout(std430, binding = 4) readonly buffer Which { int which[]; };  // (hypotheses,): observation set

uniform int n_views;
uniform int words;   // ceil(W / 32)
uniform int height;  // H px
uniform int layers;  // layers drawn in this chunk

void main() {
    int g = int(gl_GlobalInvocationID.x);
    int layer = g / height;
    int y = g - layer * height;
    if (layer >= layers) return;
    int view = layer % n_views;
    int obs_layer = which[layer / n_views] * n_views + view;
    uint b = 0u, h = 0u;
    for (int x = 0; x < words; ++x) {
        ivec3 c = ivec3(x, y, layer);
        uint v = imageLoad(visited, c).r;
        uint o = imageLoad(observed, ivec3(x, y, obs_layer)).r;
        b += uint(bitCount(v & ~o));
        h += uint(bitCount(v & o));
        imageStore(visited, c, uvec4(0u));
    }
    if (b != 0u) atomicAdd(counts[2 * layer], b);
    if (h != 0u) atomicAdd(counts[2 * layer + 1], h);
}
