// Renders what tests/test_threejs.py asks for (config.json) and posts the float buffers back.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

async function post(name, body) {
  await fetch('/result/' + name, { method: 'POST', body });
}

async function main() {
  const cfg = await (await fetch('/config.json')).json();
  const W = cfg.width, H = cfg.height;
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setPixelRatio(1);
  renderer.setSize(W, H);
  renderer.setClearColor(0x000000, 0);
  renderer.shadowMap.enabled = true;
  renderer.shadowMap.type = THREE[cfg.shadow_type];
  const gltf = await new GLTFLoader().loadAsync('/scene.glb');
  const scene = gltf.scene;
  const meshes = [];
  let light = null;
  scene.traverse((o) => {
    if (o.isMesh) {
      o.material = new THREE.MeshLambertMaterial({ color: 0xffffff });  // FrontSide: three's default
      o.castShadow = true;
      o.receiveShadow = true;
      meshes.push(o);
    }
    if (o.isLight) light = o;
  });
  const camera = gltf.cameras[0];  // the exported glTF camera node
  camera.aspect = W / H;
  camera.updateProjectionMatrix();
  // The exported KHR_lights_punctual light, with the exported shadow camera (cameras.json).
  const s = cfg.light.poses.threejs.shadow;
  light.decay = 0;
  light.intensity = 1;
  light.castShadow = true;
  light.shadow.mapSize.set(s.mapSize, s.mapSize);
  light.shadow.camera.near = s.near;
  light.shadow.camera.far = s.far;
  light.shadow.bias = cfg.bias;
  light.shadow.normalBias = 0;
  light.shadow.radius = 1;
  light.shadow.camera.updateProjectionMatrix();
  scene.updateMatrixWorld(true);

  // Camera window depth: a float depth texture, copied by a full-screen quad into a float target.
  const depthTarget = new THREE.WebGLRenderTarget(W, H, { type: THREE.FloatType });
  depthTarget.depthTexture = new THREE.DepthTexture(W, H);
  depthTarget.depthTexture.type = THREE.FloatType;
  renderer.setRenderTarget(depthTarget);
  renderer.render(scene, camera);
  const copy = new THREE.Mesh(new THREE.PlaneGeometry(2, 2), new THREE.ShaderMaterial({
    uniforms: { tDepth: { value: depthTarget.depthTexture } },
    vertexShader: 'varying vec2 vUv; void main() { vUv = uv; gl_Position = vec4(position.xy, 0.0, 1.0); }',
    fragmentShader: 'uniform sampler2D tDepth; varying vec2 vUv; ' +
      'void main() { gl_FragColor = vec4(texture2D(tDepth, vUv).x, 0.0, 0.0, 1.0); }',
  }));
  const quadScene = new THREE.Scene();
  quadScene.add(copy);
  const out = new THREE.WebGLRenderTarget(W, H, { type: THREE.FloatType });
  const colour = new THREE.WebGLRenderTarget(W, H, { type: THREE.FloatType, samples: cfg.samples || 0 });
  const pixels = new Float32Array(W * H * 4);
  renderer.setRenderTarget(out);
  renderer.render(quadScene, new THREE.OrthographicCamera(-1, 1, 1, -1, 0, 1));
  renderer.readRenderTargetPixels(out, 0, 0, W, H, pixels);
  await post('depth', pixels);

  // World position per pixel (float32, as the camera pass interpolates it): where each receiver is.
  const positionMaterial = new THREE.ShaderMaterial({
    vertexShader: 'varying vec3 vWorld; void main() { vec4 w = modelMatrix * vec4(position, 1.0); ' +
      'vWorld = w.xyz; gl_Position = projectionMatrix * viewMatrix * w; }',
    fragmentShader: 'varying vec3 vWorld; void main() { gl_FragColor = vec4(vWorld, 1.0); }',
  });
  const materials = meshes.map((m) => m.material);  // gltf.scene is a Group: no overrideMaterial
  for (const m of meshes) m.material = positionMaterial;
  renderer.setRenderTarget(out);
  renderer.clear();
  renderer.render(scene, camera);
  renderer.readRenderTargetPixels(out, 0, 0, W, H, pixels);
  await post('position', pixels);
  meshes.forEach((m, i) => { m.material = materials[i]; });

  // Lit (with shadows) and unlit (receiveShadow off) radiance, linear, before any output encoding.
  for (const [name, receive] of [['lit', true], ['unlit', false]]) {
    for (const m of meshes) { m.receiveShadow = receive; m.material.needsUpdate = true; }
    renderer.setRenderTarget(colour);
    renderer.clear();
    renderer.render(scene, camera);
    renderer.setRenderTarget(null);
    renderer.readRenderTargetPixels(colour, 0, 0, W, H, pixels);
    await post(name, pixels);
    if (receive) {
      // The light pass of that render: RGBA8 packed window depth (packDepthToRGBA), row 0 at the bottom.
      const R = s.mapSize, packed = new Uint8Array(R * R * 4);
      renderer.readRenderTargetPixels(light.shadow.map, 0, 0, R, R, packed);
      await post('shadow_map', packed);
    }
  }
  await post('done', new Float32Array(0));
}

main().catch(async (e) => { await fetch('/error', { method: 'POST', body: String(e && e.stack || e) }); });
