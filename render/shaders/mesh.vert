#version 330 core
// physrig's vertex shader for RenderOptions(shading="fast"), in place of pyrender's mesh.vert.
//
// The same inputs, uniforms and outputs as pyrender's for parts lit per pixel. With
// PER_VERTEX_LIGHTING (parts whose highlight is broad: see mesh.frag) it also evaluates
// mesh.frag's lighting here, once a vertex instead of once a pixel, split into what
// multiplies the base colour (diffuse_light) and what adds to it (specular_light), so that a
// texture still applies per pixel.

layout(location = 0) in vec3 position;
#ifdef NORMAL_LOC
layout(location = NORMAL_LOC) in vec3 normal;
#endif
#ifdef TEXCOORD_0_LOC
layout(location = TEXCOORD_0_LOC) in vec2 texcoord_0;
#endif
#ifdef COLOR_0_LOC
layout(location = COLOR_0_LOC) in vec4 color_0;
#endif
layout(location = INST_M_LOC) in mat4 inst_m;

uniform mat4 M;
uniform mat4 V;
uniform mat4 P;

#ifdef PER_VERTEX_LIGHTING
struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
};

struct Material {  // as declared in mesh.frag (a uniform both stages use must match)
    vec3 emissive_factor;
    vec4 base_color_factor;
    float metallic_factor;
    float roughness_factor;
#ifdef HAS_BASE_COLOR_TEX
    sampler2D base_color_texture;
#endif
};

uniform Material material;
uniform DirectionalLight directional_lights[MAX_DIRECTIONAL_LIGHTS];
uniform int n_directional_lights;
uniform vec3 cam_pos;

out vec3 diffuse_light;
out vec3 specular_light;

const float PI = 3.141592653589793;
const float MIN_ROUGHNESS = 0.04;
#else
out vec3 frag_position;
#ifdef NORMAL_LOC
out vec3 frag_normal;
#endif
#endif
#ifdef TEXCOORD_0_LOC
out vec2 uv_0;
#endif
#ifdef COLOR_0_LOC
out vec4 color_multiplier;
#endif

void main()
{
    gl_Position = P * V * M * inst_m * vec4(position, 1);  // as pyrender's, to the last bit
    mat4 model = M * inst_m;
    vec3 world = vec3(model * vec4(position, 1.0));
#ifdef NORMAL_LOC
    vec3 n = normalize(vec3(transpose(inverse(model)) * vec4(normal, 0.0)));
#endif
#ifdef PER_VERTEX_LIGHTING
    vec3 v = normalize(cam_pos - world);
#ifndef NORMAL_LOC
    vec3 n = v;
#endif
    float metallic = clamp(material.metallic_factor, 0.0, 1.0);
    float roughness = clamp(material.roughness_factor, MIN_ROUGHNESS, 1.0);
    float alpha = roughness * roughness;
    float shininess = max(2.0 / (alpha * alpha) - 2.0, 1.0);
    float normalization = (shininess + 2.0) / (8.0 * PI);
    vec3 f0 = mix(vec3(MIN_ROUGHNESS), material.base_color_factor.rgb, metallic);
    float kd = (1.0 - MIN_ROUGHNESS) * (1.0 - metallic) / PI;
    diffuse_light = vec3(0.0);
    specular_light = vec3(0.0);
    for (int i = 0; i < n_directional_lights; i++) {
        vec3 l = -directional_lights[i].direction;
        float nl = dot(n, l);
        if (nl <= 0.0) {
            continue;
        }
        vec3 h = normalize(l + v);
        float vh = clamp(dot(v, h), 0.0, 1.0);
        vec3 fresnel = f0 + (1.0 - f0) * pow(1.0 - vh, 5.0);
        float highlight = normalization * pow(clamp(dot(n, h), 0.0, 1.0), shininess);
        vec3 radiance = nl * directional_lights[i].intensity * directional_lights[i].color;
        diffuse_light += radiance * (1.0 - fresnel) * kd;
        specular_light += radiance * fresnel * highlight;
    }
#else
    frag_position = world;
#ifdef NORMAL_LOC
    frag_normal = n;
#endif
#endif
#ifdef TEXCOORD_0_LOC
    uv_0 = texcoord_0;
#endif
#ifdef COLOR_0_LOC
    color_multiplier = color_0;
#endif
}
