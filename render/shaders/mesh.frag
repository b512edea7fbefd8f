#version 330 core
// physrig's surface shading: RenderOptions(shading="fast") uses it in place of pyrender's mesh.frag.
//
// The same inputs and uniforms as pyrender's metallic-roughness shader, a cheaper model:
// Lambert diffuse plus a normalized Blinn-Phong highlight per directional light (the
// exponent from the roughness, s = 2 / alpha^2 - 2, alpha = roughness^2; Schlick's
// Fresnel), ambient, gamma 2.2. On llvmpipe it halves the time of a 640x480 face frame
// (no point or spot lights, no shadows: the face renderer uses neither).
//
// With PER_VERTEX_LIGHTING the lighting comes interpolated from mesh.vert, which evaluated
// it at the vertices: for parts whose highlight is broad (roughness >= 0.4: skin and
// tongue, exponent <= 60, a lobe of 7 degrees or more against the few degrees the normal
// turns across a triangle of the face) it is the same picture, drawn in about 60% of the
// time on llvmpipe. Glossy parts (the eyes' glints, the teeth) are lit per pixel.

struct DirectionalLight {
    vec3 color;
    float intensity;
    vec3 direction;
};

struct Material {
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
uniform vec3 ambient_light;

#ifdef PER_VERTEX_LIGHTING
in vec3 diffuse_light;
in vec3 specular_light;
#else
in vec3 frag_position;
#ifdef NORMAL_LOC
in vec3 frag_normal;
#endif
#endif
#ifdef TEXCOORD_0_LOC
in vec2 uv_0;
#endif
#ifdef COLOR_0_LOC
in vec4 color_multiplier;
#endif

out vec4 frag_color;

const float PI = 3.141592653589793;
const float MIN_ROUGHNESS = 0.04;

void main()
{
    vec4 base = material.base_color_factor;
#ifdef HAS_BASE_COLOR_TEX
    vec4 texel = texture(material.base_color_texture, uv_0);
    base *= vec4(pow(texel.rgb, vec3(2.2)), texel.a);  // sRGB to linear
#endif
#ifdef COLOR_0_LOC
    base *= color_multiplier;
#endif
#ifdef PER_VERTEX_LIGHTING
    vec3 color = base.rgb * (diffuse_light + ambient_light) + specular_light + material.emissive_factor;
#else
    float metallic = clamp(material.metallic_factor, 0.0, 1.0);
    float roughness = clamp(material.roughness_factor, MIN_ROUGHNESS, 1.0);
    float alpha = roughness * roughness;
    float shininess = max(2.0 / (alpha * alpha) - 2.0, 1.0);
    float normalization = (shininess + 2.0) / (8.0 * PI);
    vec3 f0 = mix(vec3(MIN_ROUGHNESS), base.rgb, metallic);
    vec3 diffuse = base.rgb * (1.0 - MIN_ROUGHNESS) * (1.0 - metallic) / PI;

    vec3 v = normalize(cam_pos - frag_position);
#ifdef NORMAL_LOC
    vec3 n = normalize(frag_normal);
#else
    vec3 n = v;
#endif
    float nv = clamp(abs(dot(n, v)), 0.001, 1.0);
    vec3 color = vec3(0.0);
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
        vec3 radiance = directional_lights[i].intensity * directional_lights[i].color;
        color += nl * radiance * ((1.0 - fresnel) * diffuse + fresnel * highlight);
    }
    color += base.rgb * ambient_light + material.emissive_factor;
#endif
    frag_color = clamp(vec4(pow(color, vec3(1.0 / 2.2)), base.a), 0.0, 1.0);
}
