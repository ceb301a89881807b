#version 450
#extension GL_ARB_shader_viewport_layer_array : require
// Projection scorer: linear-blend skinning + projection, one instance per (hypothesis, view).
// Instance i draws hypothesis i / n_views of the chunk into texture-array layer i, seen by view i % n_views.
// INFLUENCES (1..4, set by the host) = the most non-zero weights any vertex has; the host sorts each
// vertex's weights in decreasing order, so the columns past INFLUENCES are all zero.
// Bone matrices come from a float texture: llvmpipe gathers texels far faster than it loads
// storage-buffer elements at per-vertex indices. View matrices: a uniform block sized to the rig.
layout(location = 0) in vec3 in_pos;      // rest pose, mm
layout(location = 1) in ivec4 in_bone;    // joint indices
layout(location = 2) in vec4 in_weight;   // blend weights, sum 1, decreasing

layout(binding = 2) uniform sampler2D bones;     // RGBA32F (3 n_joints, n_chunk): row h = hypothesis h,
                                                 // texel 3 j + r = row r of joint j's 3x4 skinning matrix
layout(std140, binding = 0) uniform Views {
    mat4 viewproj[N_VIEWS];  // world mm -> GL clip space, per view (N_VIEWS set by the host)
};
uniform int n_views;

void main() {
    int hyp = gl_InstanceID / n_views;
    int view = gl_InstanceID - hyp * n_views;
    vec4 r0 = vec4(0.0), r1 = vec4(0.0), r2 = vec4(0.0);  // the blended 3x4 matrix, row by row
    for (int q = 0; q < INFLUENCES; ++q) {
        float w = in_weight[q];
        int o = in_bone[q] * 3;
        r0 += w * texelFetch(bones, ivec2(o, hyp), 0);
        r1 += w * texelFetch(bones, ivec2(o + 1, hyp), 0);
        r2 += w * texelFetch(bones, ivec2(o + 2, hyp), 0);
    }
    vec4 p = vec4(in_pos, 1.0);
    gl_Position = viewproj[view] * vec4(dot(r0, p), dot(r1, p), dot(r2, p), 1.0);
    gl_Layer = gl_InstanceID;
}
