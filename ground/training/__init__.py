"""Training and export of the navigation models: the DQN/PDQN trainer and its replay buffer,
federated DQN (in-process and Flower), MADDPG/DDPG, the ViT obstacle detector, and the ONNX
exporters with their model cards."""
