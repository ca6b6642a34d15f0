# One latent vector per detected object, for object matching and inspection.
# header.stamp is the stamp of the input frame the latents were computed from.
std_msgs/Header header

# Detection ids, in the same order and with the same values as the `id` fields of the
# Detection3DArray / Detection2DArray published for the same frame.
string[] ids

# Length of each latent vector.
uint32 dim

# Row-major matrix of shape [len(ids), dim].
float32[] data
