# Algorithm 1 of the thesis: co-evolutionary ES on the member-averaged critic score
# (ppgail.train.es; its own settings are the `es` group). docs/trainers.md
name: es
label: es                # what run names call this option
stratify: {attack_share: null, fitness_share: null, critic_share: null, bc_share: '${bc.attack_share}', radius: 8.0}   # attack: predator within radius (arena units) of a prey   # null = today's ds.sample (attack_weight oversampling)
