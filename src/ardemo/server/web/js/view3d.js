// The operator pages' 3-D view in the robot base frame (z up, metres): a camera looking at the
// arm's workspace, orbit controls, lights, a floor grid and the base axes. Shared by the console
// and the episode view; the headset page has no such view (WebXR places its camera).
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { lights } from './common.js';

export function baseFrameView(scene, canvas, target) {
  const camera = new THREE.PerspectiveCamera(50, 1, 0.02, 30);
  camera.up.set(0, 0, 1); // the robot base frame is z up
  camera.position.set(1.9, -1.3, 1.4);
  const controls = new OrbitControls(camera, canvas);
  controls.target.set(...target);
  controls.update();
  lights(scene);
  const grid = new THREE.GridHelper(3, 30, 0x556677, 0x334455);
  grid.rotation.x = Math.PI / 2;
  scene.add(grid);
  scene.add(new THREE.AxesHelper(0.3));
  return { camera, controls };
}
