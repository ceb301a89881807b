#version 330
#extension GL_ARB_shader_viewport_layer_array : require
// Linear-blend skinning + per-camera projection of one body, instanced over (frame, camera) images.
// Instance i draws image (first_image + i) of the batch into layer i of a layered framebuffer:
// frame = image / n_cams, camera = image % n_cams. Every image has the same window origin, so an
// image's pixels do not depend on where it sits in the batch.

uniform sampler2D bones;   // RGBA32F, (3*J) x n_frames: row r of skinning matrix S_j at texel (3j + r, frame)
uniform sampler2D cams;    // RGBA32F, 4 x n_cams: row r of (GL projection @ view) at texel (r, camera)
uniform int n_cams;
uniform int first_image;   // global index of the image drawn by instance 0
uniform int first_frame;   // frame held by row 0 of `bones`

in vec3 in_pos;            // rest-pose vertex, mm
in ivec4 in_bone;
in vec4 in_weight;

out float v_zcam;          // camera z, mm

vec4 bone_row(int j, int r, int frame) {
    return texelFetch(bones, ivec2(3 * j + r, frame), 0);
}

void main() {
    int image = first_image + gl_InstanceID;
    int frame = image / n_cams;
    int cam = image - frame * n_cams;
    frame -= first_frame;
    vec4 p = vec4(in_pos, 1.0);
    vec3 w = vec3(0.0);
    for (int k = 0; k < 4; ++k) {
        if (in_weight[k] == 0.0) continue;
        w += in_weight[k] * vec3(dot(bone_row(in_bone[k], 0, frame), p),
                                 dot(bone_row(in_bone[k], 1, frame), p),
                                 dot(bone_row(in_bone[k], 2, frame), p));
    }
    vec4 q = vec4(w, 1.0);
    gl_Position = vec4(dot(texelFetch(cams, ivec2(0, cam), 0), q), dot(texelFetch(cams, ivec2(1, cam), 0), q),
                       dot(texelFetch(cams, ivec2(2, cam), 0), q), dot(texelFetch(cams, ivec2(3, cam), 0), q));
    v_zcam = gl_Position.w;  // the projection's last row is (0, 0, 1, 0)
    gl_Layer = gl_InstanceID;
}
