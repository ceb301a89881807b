#version 450
#extension GL_ARB_shader_viewport_layer_array : require
// Projection scorer: linear-blend skinning + projection, one instance per (hypothesis, view).
// Instance i draws hypothesis i / n_views of the chunk into texture-array layer i, seen by view i % n_views.
layout(location = 0) in vec3 in_pos;      // rest pose, mm
layout(location = 1) in ivec4 in_bone;    // joint indices
layout(location = 2) in vec4 in_weight;   // blend weights, sum 1

layout(std430, binding = 0) readonly buffer Bones {
    vec4 bones[];   // (n_chunk, n_joints, 3) rows of the 3x4 skinning matrices
};

uniform mat4 viewproj[MAX_VIEWS];  // world mm -> GL clip space, per view
uniform int n_views;
uniform int n_joints;

void main() {
    int hyp = gl_InstanceID / n_views;
    int view = gl_InstanceID - hyp * n_views;
    int base = hyp * n_joints * 3;
    vec4 p = vec4(in_pos, 1.0);
    vec3 s = vec3(0.0);
    for (int q = 0; q < 4; ++q) {
        float w = in_weight[q];
        if (w != 0.0) {
            int o = base + in_bone[q] * 3;
            s += w * vec3(dot(bones[o], p), dot(bones[o + 1], p), dot(bones[o + 2], p));
        }
    }
    gl_Position = viewproj[view] * vec4(s, 1.0);
    gl_Layer = gl_InstanceID;
}
